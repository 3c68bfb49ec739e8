// Damaged, foreign and half-written files given to every reader: `atc analyze`, `atc merge` and
// `atc run --from`. Each must exit 2 with one line on stderr that starts with `atc: error: ` and
// names the file, never crash or hang (timeout 60), and write nothing.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/stat.h>

#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <string>
#include <vector>

#include "fixtures.h"
#include "reliability_support.h"

namespace atc::reliability {
namespace {

struct Reader {
  const char* name;
  std::string (*args)(const std::string& file, const std::string& out);
};

const Reader kReaders[] = {
    {"analyze",
     [](const std::string& f, const std::string& out) {
       return "analyze " + Q(f) + " --json " + Q(out + "/report.json");
     }},
    {"merge", [](const std::string& f,
                 const std::string& out) { return "merge " + Q(out + "/merged.h5") + " " + Q(f); }},
    {"run --from",
     [](const std::string& f, const std::string& out) {
       return "run --from " + Q(f) + " --run 0 -o " + Q(out + "/replay.h5");
     }},
};

/// Checks one reader's outcome on a hostile file; returns "" if it refused it cleanly.
std::string Verdict(const Outcome& r, const std::map<std::string, long long>& out_after) {
  std::string why = RefusalProblems(r);
  if (!out_after.empty()) why += (why.empty() ? "" : "; ") + std::string("wrote") + Describe(out_after);
  return why.empty() ? "" : why + "; stderr: " + r.err.substr(0, 300);
}

class ReliabilityHostileFile : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_TRUE(dir_.ok());
    ASSERT_TRUE(SharedFixtures::Get().ok()) << SharedFixtures::Get().error();
    good_ = SharedFixtures::Get() / "sweep.h5";
  }
  /// Runs every reader on `file`; returns the number of refusals and records failures.
  int RefusedByEveryReader(const std::string& file, const std::string& label) {
    int refused = 0;
    for (const Reader& rd : kReaders) {
      TempDir out("hostile_out");
      const Outcome r = Atc(rd.args(file, out.path()), dir_.path());
      const std::string why = Verdict(r, Snapshot(out.path()));
      ++tried_;
      const bool named = r.err.find(file.substr(file.rfind('/') + 1)) != std::string::npos;
      if (why.empty() && named)
        ++refused;
      else
        ADD_FAILURE() << rd.name << " on " << label << " (" << file
                      << "): " << (why.empty() ? "the error does not name the file: " + r.err : why);
    }
    return refused;
  }
  /// Writes the variants of make_hostile_files.py into dir_; returns the names of those whose
  /// content (not layout) is wrong (`content_*`), or of all the others but `value_*`.
  std::vector<std::string> Generate(bool content) { return GenerateNamed(content ? "content_" : ""); }
  /// The variants whose names start with `prefix`; "" for those that start with none of
  /// content_ and value_.
  std::vector<std::string> GenerateNamed(const std::string& prefix) {
    const Outcome gen =
        Shell(Q(kPython) + " " + Q(kHere + "/make_hostile_files.py") + " " + Q(good_) + " " + Q(dir_.path()),
              dir_.path());
    EXPECT_EQ(gen.exit_code, 0) << gen.err;
    std::vector<std::string> files;
    for (const auto& [name, size] : Snapshot(dir_.path()))
      if (name.size() > 3 && name.compare(name.size() - 3, 3, ".h5") == 0) {
        bool special = false;
        for (const char* p : {"content_", "value_", "outside_", "judged_", "huge_", "text_", "trust_", "attr_", "grid_",
                              "budget_", "large_"})
          special |= name.rfind(p, 0) == 0;
        if (prefix.empty() ? !special : name.rfind(prefix, 0) == 0) files.push_back(name);
      }
    return files;
  }
  /// Writes the `large_*` or `budget_*` files (make_hostile_files.py --only WHICH) into dir_.
  void GenerateOnly(const std::string& which) {
    const Outcome gen = Shell(Q(kPython) + " " + Q(kHere + "/make_hostile_files.py") + " " + Q(good_) + " " +
                                  Q(dir_.path()) + " --only " + which,
                              dir_.path());
    ASSERT_EQ(gen.exit_code, 0) << gen.err;
  }
  /// `atc ARGS` under /usr/bin/time: its outcome and peak resident memory in MB.
  Outcome Measured(const std::string& args, const std::string& env, double* peak_mb) {
    const std::string mem = dir_ / ".maxrss";
    const Outcome r = Shell(env + " /usr/bin/time -f %M -o " + Q(mem) + " timeout -k 5 60 " + Q(kAtc) + " " + args,
                            dir_.path());
    // The last line: GNU time puts "Command exited with non-zero status N" before it when the
    // command fails (read as 0 MB, every refusal "stayed below" any bound).
    std::string text = Slurp(mem);
    while (!text.empty() && text.back() == '\n') text.pop_back();
    *peak_mb = std::atof(text.substr(text.find_last_of('\n') == std::string::npos ? 0 : text.find_last_of('\n') + 1).c_str()) /
               1024.0;
    EXPECT_GT(*peak_mb, 0.0) << "no peak measured: " << text;
    ::unlink(mem.c_str());
    return r;
  }
  void Summary(const char* what, int refused) {
    std::printf("[ measured ] %s: %d reader runs, %d refused correctly\n", what, tried_, refused);
  }
  TempDir dir_{"hostile"};
  std::string good_;
  int tried_ = 0;
};

TEST_F(ReliabilityHostileFile, TruncatedEmptyTextAndGarbageFilesAreRefused) {
  const std::string data = Slurp(good_);
  ASSERT_GT(data.size(), 4000u);
  std::vector<std::string> files;
  for (size_t n : {size_t{8}, size_t{100}, size_t{512}, size_t{2048}, data.size() / 4, data.size() / 2,
                   data.size() - 2000, data.size() - 100, data.size() - 1}) {
    const std::string p = dir_ / ("truncated_" + std::to_string(n) + ".h5");
    std::ofstream(p, std::ios::binary) << data.substr(0, n);
    files.push_back(p);
  }
  { std::ofstream(dir_ / "zero_bytes.h5"); }
  { std::ofstream(dir_ / "text.h5") << "[robot]\nm1 = 1\nthis is a text file, not HDF5\n"; }
  {
    // The HDF5 signature followed by deterministic garbage.
    std::string g = "\x89HDF\r\n\x1a\n";
    uint32_t x = 12345;
    while (g.size() < 8192) {
      x = x * 1664525u + 1013904223u;
      g += static_cast<char>(x >> 24);
    }
    std::ofstream(dir_ / "signature_then_garbage.h5", std::ios::binary) << g;
  }
  {
    // A real file with a block in the middle overwritten by zeros.
    std::string z = data;
    for (size_t i = z.size() / 3; i < z.size() / 3 + 4096 && i < z.size(); ++i) z[i] = 0;
    std::ofstream(dir_ / "zeroed_block.h5", std::ios::binary) << z;
  }
  for (const char* n : {"zero_bytes.h5", "text.h5", "signature_then_garbage.h5"}) files.push_back(dir_ / n);
  int refused = 0;
  for (const std::string& f : files) refused += RefusedByEveryReader(f, f.substr(f.rfind('/') + 1));
  // A block of zeros inside the file may go unnoticed (HDF5 has no checksums on raw data), and
  // run --from does not read the trajectories: require no crash or hang, and exit 0, or exit 2
  // with exactly one error line. (analyze used to add HDF5's error stack, ~90 lines, printed by
  // its worker threads: HDF5 is thread-safe and its automatic error printing is per thread.)
  for (const std::string threads : {"1", "2"}) {
    for (const Reader& rd : kReaders) {
      TempDir out("hostile_out");
      std::string args = rd.args(dir_ / "zeroed_block.h5", out.path());
      if (std::string(rd.name) == "analyze") args += " --threads " + threads;
      const Outcome r = Atc(args, dir_.path());
      EXPECT_TRUE(r.exit_code == 0 || r.exit_code == 2)
          << rd.name << " on zeroed_block.h5: exit " << r.exit_code;
      if (r.exit_code == 2) {
        EXPECT_EQ(r.err.rfind("atc: error: ", 0), 0u) << r.err.substr(0, 400);
        EXPECT_EQ(Count(r.err, '\n'), 1) << rd.name << ": " << r.err.substr(0, 400);
      }
      if (r.exit_code == 0) {
        EXPECT_EQ(r.err, "");
      }
    }
  }
  Summary("truncated, empty, text and garbage files", refused);
  EXPECT_EQ(refused, tried_);
}

TEST_F(ReliabilityHostileFile, ForeignLayoutsMissingDatasetsAndWrongShapesAreRefused) {
  int refused = 0;
  const std::vector<std::string> files = Generate(false);
  ASSERT_GE(files.size(), 39u);
  for (const std::string& f : files) refused += RefusedByEveryReader(dir_ / f, f);
  Summary("foreign layouts, missing datasets, wrong shapes and types", refused);
  EXPECT_EQ(refused, tried_);
}

/// The layout is right, the content is not: a stored configuration that does not validate, draws
/// of a key that does not exist, a /runs table with two of its fields, an absurd sweep_runs. When
/// these tests were written analyze and merge accepted all but the last, and merge died of
/// std::bad_alloc (exit 1) on sweep_runs = 1e15. Later: kind = banana, save = partial,
/// allow_unstable_gains = 7 and an empty or blank /config (which replayed the built-in defaults as
/// the file's configuration) were accepted by every reader.
TEST_F(ReliabilityHostileFile, FilesWhoseContentIsWrongAreRefusedNamingTheFile) {
  int refused = 0;
  const std::vector<std::string> files = Generate(true);
  ASSERT_EQ(files.size(), 9u);
  for (const std::string& f : files) refused += RefusedByEveryReader(dir_ / f, f);
  Summary("right layout, wrong content", refused);
  EXPECT_EQ(refused, tried_);
}

/// Every attribute and dataset the readers read, with a value of the wrong rank, shape, class or
/// size: arrays where one value is expected, integers for strings and strings for integers,
/// floats for integers, integer-typed trajectories, a /config declaring 1 GB. When these tests
/// were written an array-valued string attribute (schema, kind, save, config_hash, shard,
/// command_line, ...) or integer attribute (sweep_runs, sweep_seed, allow_unstable_gains) made
/// every reader read several values into a one-element buffer (SIGSEGV, SIGABRT, heap
/// corruption); sweep_runs = 4.5 and integer-typed /time or q were converted and accepted.
TEST_F(ReliabilityHostileFile, ValuesOfTheWrongRankClassOrSizeAreRefused) {
  int refused = 0;
  const std::vector<std::string> files = GenerateNamed("value_");
  ASSERT_GE(files.size(), 116u);
  for (const std::string& f : files) refused += RefusedByEveryReader(dir_ / f, f);
  Summary("values of the wrong rank, shape, class or size", refused);
  EXPECT_EQ(refused, tried_);
}

/// Objects that reach outside the file: external storage, external links, virtual datasets (also
/// with a missing source, whose fill values were judged as data) and soft links. When these tests
/// were written the readers followed them: a /config kept in a private file made the error line
/// print that file's bytes, merge copied them into its output, and a virtual /time or q whose
/// source was missing was read as zeros. Each must be refused, and the private bytes must reach
/// neither stdout, stderr nor any file written.
TEST_F(ReliabilityHostileFile, ObjectsStoredOutsideTheFileAreRefusedAndNeverRead) {
  const std::string secret = "SECRET-PRIVATE-BYTES-7c1f";
  int refused = 0;
  const std::vector<std::string> files = GenerateNamed("outside_");
  ASSERT_GE(files.size(), 14u);
  for (const std::string& f : files) {
    refused += RefusedByEveryReader(dir_ / f, f);
    for (const Reader& rd : kReaders) {
      TempDir out("hostile_out");
      const Outcome r = Atc(rd.args(dir_ / f, out.path()), dir_.path());
      EXPECT_EQ(r.out.find(secret), std::string::npos) << rd.name << " on " << f << " printed the private bytes";
      EXPECT_EQ(r.err.find(secret), std::string::npos) << rd.name << " on " << f << ": " << r.err.substr(0, 300);
      for (const auto& [name, size] : Snapshot(out.path()))
        if (size > 0) {
          EXPECT_EQ(Slurp(out / name).find(secret), std::string::npos) << rd.name << " wrote them to " << name;
        }
    }
  }
  Summary("objects stored outside the file", refused);
  EXPECT_EQ(refused, tried_);
}

/// False passes: atc analyze judged only the samples before the first non-finite one and called
/// a run with none "passed every check", and never compared the trajectories with /runs. So one
/// NaN at sample 0 of a run that fails (judged_perturbed, exit 4) made it exit 0; so did a NaN in
/// a run whose status is ok, all-NaN trajectories, and a file of 0 runs ("0 of 0 runs"). Each
/// must now fail (4: the check "complete") or be refused (2); none may pass.
TEST_F(ReliabilityHostileFile, IncompleteTrajectoriesAreNeverAPass) {
  const std::vector<std::string> files = GenerateNamed("judged_");
  ASSERT_EQ(files.size(), 7u);
  for (const std::string& f : files) {
    const Outcome r = Atc("analyze " + Q(dir_ / f) + " --threads 1", dir_.path());
    const bool refused = r.exit_code == 2 && RefusalProblems(r).empty();
    EXPECT_TRUE(r.exit_code == 4 || refused) << f << ": exit " << r.exit_code << "\n" << r.out << r.err;
    if (f != "judged_perturbed.h5" && r.exit_code == 4) {
      EXPECT_NE(r.out.find("failed complete:"), std::string::npos) << f << ":\n" << r.out;
    }
  }
  const Outcome none = Atc("analyze " + Q(dir_ / "judged_no_runs.h5"), dir_.path());
  EXPECT_EQ(none.exit_code, 2) << none.out << none.err;
  EXPECT_NE(none.err.find("no runs"), std::string::npos) << none.err;
}

/// Small files declaring datasets far larger than they store (chunked and never written): /time of
/// 2e8 and 1e7 values, /runs of 1e7 rows, draws of 1e7. When these tests were written analyze and
/// merge allocated the declared size (1.6 GB for the 2e8 /time) before refusing. Each must be
/// refused by every reader, none of which may grow beyond 400 MB (the largest child's peak RSS).
/// Control bytes in a file's /runs text (status, message, failed_checks) reached stdout raw (a
/// terminal cleared, retitled, rang), and a status filling its field without a NUL was read
/// past its end. Every command that prints a file's text shows such bytes as \xHH.
TEST_F(ReliabilityHostileFile, ControlBytesInAFilesTextNeverReachTheTerminalRaw) {
  const std::vector<std::string> files = GenerateNamed("text_");
  ASSERT_EQ(files.size(), 3u);
  for (const std::string& f : files) {
    const std::string path = dir_ / f;
    for (const std::string& cmd : {"analyze " + Q(path), "analyze " + Q(path) + " --runs 0-1",
                                   "merge " + Q(dir_ / ("m_" + f)) + " " + Q(path)}) {
      const Outcome r = Atc(cmd, dir_.path());
      EXPECT_FALSE(r.crashed()) << f << ": " << cmd;
      for (const std::string* stream : {&r.out, &r.err})
        for (char ch : *stream) {
          const auto u = static_cast<unsigned char>(ch);
          if ((u < 0x20 && ch != '\n') || u == 0x7f) {
            ADD_FAILURE() << f << ": " << cmd << ": a raw control byte 0x" << std::hex << int(u) << " in\n" << *stream;
            break;
          }
        }
    }
  }
}

TEST_F(ReliabilityHostileFile, HugeDeclaredShapesAreRefusedBeforeAllocating) {
  int refused = 0;
  const std::vector<std::string> files = GenerateNamed("huge_");
  ASSERT_EQ(files.size(), 8u);
  for (const std::string& f : files) refused += RefusedByEveryReader(dir_ / f, f);
  struct rusage ru {};
  ASSERT_EQ(getrusage(RUSAGE_CHILDREN, &ru), 0);
  EXPECT_LT(ru.ru_maxrss, 400L * 1024) << "a reader (or the generator) peaked at " << ru.ru_maxrss / 1024 << " MB";
  Summary("huge declared shapes", refused);
  EXPECT_EQ(refused, tried_);
}

/// What a file says about itself that can be recomputed from its /config (issue 22 section 7):
/// the configuration hash (of /config itself, not a label), the sweep's seed and runs, each
/// run's grid values (from its index) and the run indices (0 <= run < sweep_runs, each once,
/// a shard's own). When these tests were written no reader recomputed any of them: analyze and
/// run --from accepted every file here, merge those its run list did not catch.
TEST_F(ReliabilityHostileFile, FilesThatContradictTheirOwnConfigAreRefused) {
  int refused = 0;
  const std::vector<std::string> files = GenerateNamed("trust_");
  ASSERT_EQ(files.size(), 10u);
  for (const std::string& f : files) refused += RefusedByEveryReader(dir_ / f, f);
  Summary("files that contradict their own /config", refused);
  EXPECT_EQ(refused, tried_);
}

/// Root attributes outside what atc writes (issue 22 section 8): sweep_seed = -1, shard = 9/2
/// (and 0/1, 1/two, a shard on a whole sweep), save = summary over stored trajectories,
/// kind = run for 2 runs. Each was accepted by every reader when these tests were written.
TEST_F(ReliabilityHostileFile, AttributesOutsideWhatAtcWritesAreRefusedNamingThem) {
  int refused = 0;
  const std::vector<std::string> files = GenerateNamed("attr_");
  ASSERT_EQ(files.size(), 7u);
  const std::map<std::string, std::string> named = {
      {"attr_sweep_seed_negative.h5", "sweep_seed"}, {"attr_shard_9_of_2.h5", "shard"},
      {"attr_shard_1_of_1.h5", "shard"}, {"attr_shard_not_a_fraction.h5", "shard"},
      {"attr_shard_of_a_whole_sweep.h5", "shard"}, {"attr_save_summary_with_trajectories.h5", "save"},
      {"attr_kind_run_with_2_runs.h5", "kind"}};
  for (const std::string& f : files) {
    refused += RefusedByEveryReader(dir_ / f, f);
    const Outcome r = Atc("analyze " + Q(dir_ / f), dir_.path());
    EXPECT_NE(r.err.find("attribute '" + named.at(f) + "'"), std::string::npos) << f << ": " << r.err;
  }
  Summary("attributes outside what atc writes", refused);
  EXPECT_EQ(refused, tried_);
}

/// A /time that is not the output grid its /config gives (issue 22 section 4): longer, of another
/// rate, or a /config with another t_final. The memory estimates count samples from /config.
TEST_F(ReliabilityHostileFile, ATimeThatIsNotTheGridOfItsConfigIsRefused) {
  int refused = 0;
  const std::vector<std::string> files = GenerateNamed("grid_");
  ASSERT_EQ(files.size(), 3u);
  for (const std::string& f : files) refused += RefusedByEveryReader(dir_ / f, f);
  Summary("a /time that is not the grid of /config", refused);
  EXPECT_EQ(refused, tried_);
}

/// Tables compressed beyond what atc writes (issue 22 section 4): 200,000 runs in 0.5 MB. The
/// bound was deflate's own 1100:1, and run --from and merge read them whole.
TEST_F(ReliabilityHostileFile, TablesCompressedBeyondWhatAtcWritesAreRefused) {
  int refused = 0;
  GenerateOnly("budget");
  std::vector<std::string> files;
  for (const auto& [name, size] : Snapshot(dir_.path()))
    if (name.rfind("budget_", 0) == 0) files.push_back(name);
  ASSERT_EQ(files.size(), 1u);
  for (const std::string& f : files) {
    refused += RefusedByEveryReader(dir_ / f, f);
    const Outcome r = Atc("run --from " + Q(dir_ / f) + " --run 0 -o " + Q(dir_ / "x.h5"), dir_.path());
    EXPECT_NE(r.err.find("at most 64:1 is accepted"), std::string::npos) << r.err;
  }
  Summary("tables compressed beyond what atc writes", refused);
  EXPECT_EQ(refused, tried_);
}

/// A valid file whose rows do not fit the memory budget (ATC_MEMORY_BUDGET_MB=40; the rows of
/// 100,000 runs need ~70 MB) is refused by every reader before it reads them, naming the budget,
/// and none grows beyond 40 MB. When this test was written `run --from` read them without any
/// check (exit 0 at 110 MB), and analyze only after reading them.
TEST_F(ReliabilityHostileFile, RowsBeyondTheMemoryBudgetAreRefusedBeforeTheyAreRead) {
  GenerateOnly("large");
  const std::string f = dir_ / "large_100000_runs.h5";
  for (const Reader& rd : kReaders) {
    TempDir out("hostile_out");
    double peak = 0;
    const Outcome r = Measured(rd.args(f, out.path()), "ATC_MEMORY_BUDGET_MB=40", &peak);
    EXPECT_TRUE(RefusalProblems(r).empty()) << rd.name << ": " << RefusalProblems(r) << ": " << r.err;
    EXPECT_NE(r.err.find("the memory budget is"), std::string::npos) << rd.name << ": " << r.err;
    EXPECT_LT(peak, 40.0) << rd.name << " grew to " << peak << " MB before refusing";
    EXPECT_TRUE(Snapshot(out.path()).empty()) << rd.name;
    std::printf("[ measured ] %s on 100,000 runs under a 40 MiB budget: exit %d, peak %.0f MB\n", rd.name, r.exit_code, peak);
  }
  // Without the budget the same file is read (run --from replays its run 0).
  TempDir out("hostile_out");
  double peak = 0;
  const Outcome r = Measured("run -q --from " + Q(f) + " --run 0 -o " + Q(out / "r.h5"), "", &peak);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  std::printf("[ measured ] run --from on 100,000 runs: peak %.0f MB\n", peak);
}

/// /figures/values and /sweep/draws chunked by row, as atc wrote them before 2026-12: read
/// whole, libhdf5 kept ~2 KB of bookkeeping per chunk (453 MB for 100,000 runs; "a 6 MB file cost
/// 1.2 GB"). Read in blocks of rows, the file of 50,000 runs stays below 100 MB, and replays.
TEST_F(ReliabilityHostileFile, TablesChunkedByRowAreReadInBoundedMemory) {
  GenerateOnly("large");
  const std::string f = dir_ / "large_50000_runs_chunked_by_row.h5";
  TempDir out("hostile_out");
  double peak = 0;
  const Outcome r = Measured("run -q --from " + Q(f) + " --run 49999 -o " + Q(out / "r.h5"), "", &peak);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_LT(peak, 100.0) << "run --from peaked at " << peak << " MB";
  std::printf("[ measured ] run --from on 50,000 runs chunked by row: peak %.0f MB\n", peak);
}

/// Shards of two different grid sweeps, labelled one sweep: the second's config_hash set to the
/// first's (merge compared that label alone), or its /config replaced by the first's too (its
/// runs' grid values then are not those of their indices). Merge joined both into a file whose
/// /config did not describe its runs, and analyze passed it. Both are refused now.
TEST_F(ReliabilityHostileFile, ShardsOfAnotherGridAreNotMerged) {
  const std::string common = " -q --threads 1 --runs 1 --seed 4 --solver.t_final=0.2 --output.rate_hz=100";
  ASSERT_EQ(Atc("sweep -o " + Q(dir_ / "a0.h5") + common + " '--sweep.controller.kp=grid 1 2' --shard 0/2", dir_.path())
                .exit_code, 0);
  ASSERT_EQ(Atc("sweep -o " + Q(dir_ / "b1.h5") + common + " '--sweep.controller.kp=grid 1 3' --shard 1/2", dir_.path())
                .exit_code, 0);
  const std::string forge = Q(kPython) + " -c " +
                            Q("import h5py, sys\n"
                              "a, b, whole = sys.argv[1], sys.argv[2], sys.argv[3] == '1'\n"
                              "with h5py.File(a, 'r') as fa, h5py.File(b, 'a') as fb:\n"
                              "    fb.attrs['config_hash'] = fa.attrs['config_hash']\n"
                              "    if whole:\n"
                              "        del fb['config']\n"
                              "        fb['config'] = fa['config'][()]\n");
  for (const char* whole : {"0", "1"}) {
    const std::string b = dir_ / (std::string("b1_forged_") + whole + ".h5");
    ASSERT_EQ(Shell("cp " + Q(dir_ / "b1.h5") + " " + Q(b) + " && " + forge + " " + Q(dir_ / "a0.h5") + " " + Q(b) + " " +
                        whole,
                    dir_.path())
                  .exit_code, 0);
    const Outcome r = Atc("merge " + Q(dir_ / "m.h5") + " " + Q(dir_ / "a0.h5") + " " + Q(b), dir_.path());
    EXPECT_TRUE(RefusalProblems(r).empty()) << (whole[0] == '1' ? "/config and hash" : "hash") << " forged: "
                                            << RefusalProblems(r) << "\n" << r.out << r.err;
    EXPECT_NE(r.err.find(whole[0] == '1' ? "of the grid in /config" : "hashes to"), std::string::npos) << r.err;
    EXPECT_FALSE(Exists(dir_ / "m.h5"));
  }
  // The two real shards of one grid sweep still merge.
  ASSERT_EQ(Atc("sweep -o " + Q(dir_ / "a1.h5") + common + " '--sweep.controller.kp=grid 1 2' --shard 1/2", dir_.path())
                .exit_code, 0);
  const Outcome ok = Atc("merge -q " + Q(dir_ / "m.h5") + " " + Q(dir_ / "a0.h5") + " " + Q(dir_ / "a1.h5"), dir_.path());
  EXPECT_EQ(ok.exit_code, 0) << ok.err;
}

/// Found by fuzz/hdf5_fuzzer: a run file with one damaged byte in its global heap (where
/// variable-length strings live) makes libhdf5 1.10.8 loop forever inside H5Aread, so every
/// reader hung (killed by the test's 60 s timeout). No HDF5 call can be interrupted: the readers
/// read a file's metadata under a 10 s deadline and then exit 2 with one line naming the file.
/// Since the readers check the global heap themselves (src/io/global_heap.h) this file is refused
/// by that check, before H5Aread, in milliseconds; the deadline stays for damage elsewhere, and no
/// file known now reaches it.
TEST_F(ReliabilityHostileFile, FileOnWhichLibhdf5LoopsIsRefusedInTime) {
  const std::string f = dir_ / "heap_loop.h5";
  ASSERT_EQ(Shell("cp " + Q(kHere + "/data/heap_loop.h5") + " " + Q(f), dir_.path()).exit_code, 0);
  int refused = RefusedByEveryReader(f, "heap_loop.h5");
  Summary("a file on which libhdf5 loops", refused);
  EXPECT_EQ(refused, tried_);
}

/// Found by fuzz/hdf5_fuzzer: run files on which libhdf5 1.10.8 reads or writes out of bounds,
/// loops forever or allocates gigabytes (counted as "known libhdf5 bugs" by fuzz.sh until the
/// readers checked what libhdf5 trusts, src/io/global_heap.h): in the global heap an object
/// declaring more bytes than its collection holds, an object index given twice, free space of 0
/// bytes (libhdf5's walk of the collection never ends), a heap object libhdf5 finds where atc's
/// first walk did not look (H5HG_read out of bounds under /config); a damaged object header; a
/// string whose characters are declared 117 MB wide (16 of them: 1.8 GB); a field of /runs at an
/// offset beyond its row (H5T__conv_struct_opt, SIGSEGV); attribute messages of the root group
/// whose parts exceed the message or whose name has no NUL (libhdf5's H5Aexists decodes them:
/// heap-buffer-overflow, use after free, H5MM_strdup past the end). Every reader now refuses them
/// before libhdf5 reads the value.
TEST_F(ReliabilityHostileFile, FilesOnWhichLibhdf5ReadOutOfBoundsAreRefused) {
  int refused = 0;
  for (const char* name : {"heap_object_beyond_collection.h5", "heap_object_beyond_collection_2.h5",
                           "heap_object_twice.h5", "heap_damaged_header.h5", "heap_free_space_of_zero_bytes.h5",
                           "heap_config_read_out_of_bounds.h5", "string_characters_declared_wide.h5",
                           "runs_field_outside_its_row.h5", "attribute_message_parts_beyond_it.h5",
                           "attribute_name_without_nul.h5", "attribute_message_use_after_free.h5"}) {
    const std::string f = dir_ / name;
    ASSERT_EQ(Shell("cp " + Q(kHere + "/data/" + name) + " " + Q(f), dir_.path()).exit_code, 0);
    refused += RefusedByEveryReader(f, name);
  }
  Summary("files on which libhdf5 read out of bounds", refused);
  EXPECT_EQ(refused, tried_);
  struct rusage ru {};
  ASSERT_EQ(getrusage(RUSAGE_CHILDREN, &ru), 0);
  EXPECT_LT(ru.ru_maxrss, 100L * 1024) << "a reader peaked at " << ru.ru_maxrss / 1024 << " MB";
}

/// A file another process (h5py) holds open for writing: HDF5's file lock refuses it; with
/// locking disabled the reader sees the half-written file and must refuse it as incomplete.
TEST_F(ReliabilityHostileFile, FileHeldOpenForWritingIsRefused) {
  int refused = 0;
  const struct {
    const char* how;
    const char* env;
  } variants[] = {{"full", ""}, {"half", ""}, {"half", "env HDF5_USE_FILE_LOCKING=FALSE "}};
  for (const auto& v : variants) {
    for (const Reader& rd : kReaders) {
      TempDir out("hostile_out");
      const std::string target = dir_ / (std::string("held_") + v.how + ".h5");
      const Outcome r =
          Shell(Q(kPython) + " " + Q(kHere + "/hold_open.py") + " " + Q(good_) + " " + Q(target) + " " +
                    v.how + " -- " + v.env + "timeout -k 5 60 " + Q(kAtc) + " " + rd.args(target, out.path()),
                dir_.path());
      const std::string why = Verdict(r, Snapshot(out.path()));
      ++tried_;
      if (why.empty())
        ++refused;
      else
        ADD_FAILURE() << rd.name << " on a file held open for writing (" << v.how << ", " << v.env
                      << "): " << why;
      ::unlink(target.c_str());
    }
  }
  Summary("files held open for writing by h5py", refused);
  EXPECT_EQ(refused, tried_);
}

/// The batch file of a sweep in progress (OUT.h5.parts/batch-*.h5.tmp) and a copy of it taken
/// mid-write.
TEST_F(ReliabilityHostileFile, BatchFileOfARunningSweepIsRefused) {
  const Outcome r =
      Shell("bash " + Q(kHere + "/while_sweep_runs.sh") + " " + Q(kAtc) + " " + Q(dir_.path()), dir_.path());
  ASSERT_EQ(r.exit_code, 0) << "the sweep's batch file never appeared: " << Slurp(dir_ / "sweep.log");
  EXPECT_TRUE(Exists(dir_ / "res/still_open")) << "the sweep closed its batch before the readers were done";
  int refused = 0;
  for (int n = 1; Exists(dir_ / ("res/" + std::to_string(n) + ".rc")); ++n) {
    const std::string base = dir_ / ("res/" + std::to_string(n));
    Outcome o;
    o.exit_code = std::stoi(Slurp(base + ".rc"));
    o.err = Slurp(base + ".err");
    ++tried_;
    const std::string why = Verdict(o, {});
    if (why.empty())
      ++refused;
    else
      ADD_FAILURE() << Slurp(base + ".cmd") << ": " << why;
  }
  EXPECT_EQ(tried_, 8);
  EXPECT_TRUE(Snapshot(dir_ / "out").empty()) << Describe(Snapshot(dir_ / "out"));
  Summary("a running sweep's batch file and a mid-write copy", refused);
  EXPECT_EQ(refused, tried_);
}

}  // namespace
}  // namespace atc::reliability
