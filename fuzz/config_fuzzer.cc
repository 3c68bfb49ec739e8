// libFuzzer target: the input is the text of an INI configuration file.
//   ApplyIni(cfg, text, "fuzz"); Validate(cfg); ToIni round trip (fuzz_common.h)
// A ConfigError from ApplyIni or Validate is the expected rejection of bad input.
#include <cstddef>
#include <cstdint>
#include <string>

#include "atc/experiment/config.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > 8192) return 0;  // configuration files are small; keep executions fast
  const std::string text(reinterpret_cast<const char*>(data), size);
  atc::experiment::Config cfg;
  try {
    atc::experiment::ApplyIni(cfg, text, "fuzz");
  } catch (const atc::experiment::ConfigError&) {
    return 0;
  }
  atc::fuzz::CheckRoundTrip(cfg);
  return 0;
}
