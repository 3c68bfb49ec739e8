// The bad-input contract over a catalogue of hostile configurations and command lines
// (tests/reliability/bad_inputs.tsv), for every section and every command: exit code 2,
// exactly one line on stderr that starts with `atc: error: ` and names the key or argument, no
// crash or hang, and nothing written.
#include <gtest/gtest.h>

#include <cstdio>

#include "bad_input_catalogue.h"

namespace atc::reliability {
namespace {

TEST(ReliabilityBadInput, CatalogueCoversEverySectionAndCommand) {
  const std::vector<BadInputCase> cases = ReadCatalogue(kHere + "/bad_inputs.tsv");
  EXPECT_GE(cases.size(), 40u);
  std::string all;
  for (const BadInputCase& c : cases) all += c.ini + " " + c.command + " " + c.must + "\n";
  for (const char* s :
       {"[robot]",    "[camera]",     "[actuator]",    "[controller]", "[initial]", "[trajectory]", "[solver]",
        "[output]",   "[sweep]",      "run -o",        "sweep -q",  "merge ",       "analyze ",
        "run --from", "nan",          "inf",           "1e12",      "--threads 0",  "--shard 3/2",
        "--runs 0",   "{unreadable}", "{file}/out.h5", "/proc/"})
    EXPECT_NE(all.find(s), std::string::npos) << "the catalogue has no case with " << s;
}

TEST(ReliabilityBadInput, EveryCataloguedCaseIsRefusedCleanly) {
  const CatalogueResult r = RunCatalogue({"ok"});
  std::printf(
      "[ measured ] bad inputs: %d tried, %d refused correctly, %d skipped, %zu not refused correctly\n",
      r.tried, r.refused, r.skipped, r.failures.size());
  for (const std::string& f : r.failures) ADD_FAILURE() << f;
  EXPECT_GE(r.tried, 40);
  EXPECT_EQ(r.refused, r.tried);
}

}  // namespace
}  // namespace atc::reliability
