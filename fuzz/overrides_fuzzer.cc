// libFuzzer target: the command-line override path. The input is lines `section.key=value`
// (split at the first '='; a line without '=' is a key with an empty value), applied in order by
// ApplyOverrides as `atc run --section.key=value ...` does, on top of the defaults; then
// Validate and the ToIni round trip (fuzz_common.h). A ConfigError is the expected rejection.
#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "atc/experiment/config.h"
#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > 8192) return 0;
  const std::string text(reinterpret_cast<const char*>(data), size);
  std::vector<std::pair<std::string, std::string>> kv;
  size_t start = 0;
  while (start <= text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    const std::string line = text.substr(start, end - start);
    if (!line.empty()) {
      const size_t eq = line.find('=');
      if (eq == std::string::npos)
        kv.emplace_back(line, "");
      else
        kv.emplace_back(line.substr(0, eq), line.substr(eq + 1));
    }
    start = end + 1;
  }
  atc::experiment::Config cfg;
  try {
    atc::experiment::ApplyOverrides(cfg, kv);
  } catch (const atc::experiment::ConfigError&) {
    return 0;
  }
  atc::fuzz::CheckRoundTrip(cfg);
  return 0;
}
