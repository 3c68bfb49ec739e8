// libFuzzer target: the command line of atc run, sweep, merge and analyze (src/cli/arguments.cc and the commands,
// Boost.Program_options underneath). The first byte picks the command; the rest, split at '\n',
// are the words after it. ParseArguments must return (any other exception escapes and is a
// crash, and a hang is a timeout: Boost 1.74 looped on words holding its message placeholders).
// An accepted command line must give back only text of its own words (the '%' encoding of Parse
// is undone), and its overrides then go through ApplyOverrides, Validate and the ToIni round trip
// (fuzz_common.h). A refusal must be one line.
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "../src/cli/commands.h"
#include "atc/experiment/config.h"
#include "fuzz_common.h"

namespace {

bool InSomeWord(const std::string& s, const std::vector<std::string>& words) {
  for (const std::string& w : words)
    if (w.find(s) != std::string::npos) return true;
  return false;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size < 1 || size > 4096) return 0;
  static const char* const kCommands[] = {"run", "sweep", "merge", "analyze"};
  const std::string command = kCommands[data[0] % 4];
  const std::string text(reinterpret_cast<const char*>(data + 1), size - 1);
  std::vector<std::string> words;
  size_t start = 0;
  while (start <= text.size()) {
    size_t end = text.find('\n', start);
    if (end == std::string::npos) end = text.size();
    words.push_back(text.substr(start, end - start));
    start = end + 1;
  }
  const atc::cli::ParsedArguments parsed = atc::cli::ParseArguments(command, words);
  if (!parsed.error.empty()) {
    if (parsed.error.find('\n') != std::string::npos) atc::fuzz::Die("a refusal of more than one line", command, parsed.error);
    return 0;
  }
  for (const std::string& p : parsed.positional)
    if (!InSomeWord(p, words)) atc::fuzz::Die("a positional word that is in no input word", command, p);
  for (const auto& [name, value] : parsed.options)
    if (!InSomeWord(value, words)) atc::fuzz::Die("an option value that is in no input word", name, value);
  for (const auto& [key, value] : parsed.overrides)
    if (!InSomeWord(key, words) || !InSomeWord(value, words))
      atc::fuzz::Die("an override that is in no input word", key, value);
  atc::experiment::Config cfg;
  try {
    atc::experiment::ApplyOverrides(cfg, parsed.overrides);
  } catch (const atc::experiment::ConfigError&) {
    return 0;
  }
  atc::fuzz::CheckRoundTrip(cfg);
  return 0;
}
