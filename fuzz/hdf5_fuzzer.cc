// libFuzzer target: the input is the bytes of an HDF5 file given to atc's readers. The seed corpus
// (fuzz/corpus/hdf5/) holds small atc files (a run, a sweep with draws, a summary-only sweep, a
// shard), so libFuzzer's mutations are damaged and hostile variants of real files.
// The bytes are written to one scratch file per process (on tmpfs when /dev/shm exists) and go
// through the reader code paths of the three commands that read files:
//   analyze     RunFileReader, the stored configuration (ApplyIni, Validate, DrawNames), every
//               run's samples (ReadSamples), VerifyRun and JudgeCompleteness
//   run --from  the draws of the first run (ApplyDraws, Validate)
//   merge       ScanRuns, and MergeSweepFiles into a scratch output
// io::FileError and experiment::ConfigError are the expected refusals; any other exception
// escapes and is a crash, as is a sanitizer report or a hang (timeout).
#include <fcntl.h>
#include <stdlib.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "atc/analysis/verification.h"
#include "atc/experiment/config.h"
#include "atc/experiment/sweep.h"
#include "atc/experiment/registry.h"
#include "atc/io/hdf5_file.h"
#include "atc/io/sweep_store.h"

namespace {

std::string ScratchDir() {
  std::string base = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : (getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp");
  std::string templ = base + "/atc-hdf5-fuzz.XXXXXX";
  if (!mkdtemp(templ.data())) abort();
  return templ;
}

void WriteFile(const std::string& path, const uint8_t* data, size_t size) {
  const int fd = ::open(path.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
  if (fd < 0) abort();
  for (size_t done = 0; done < size;) {
    const ssize_t n = ::write(fd, data + done, size - done);
    if (n <= 0) abort();
    done += static_cast<size_t>(n);
  }
  ::close(fd);
}

void Analyze(const atc::io::RunFileReader& in, const atc::experiment::Config& base) {
  if (!in.has_trajectories()) return;
  atc::io::CheckFileMatchesModel(in, *atc::experiment::MakeModel(base));
  atc::experiment::SampleLog log;
  for (size_t k = 0; k < in.runs().size() && k < 8; ++k) {
    in.ReadSamples(k, &log);
    const atc::experiment::Config c = atc::experiment::StoredRunConfig(base, in.meta().draw_names, in.draws(k));
    if (in.time().size() > 4096) continue;  // keep executions fast
    atc::analysis::RunVerification v = atc::analysis::VerifyRun(c, in.time(), log);
    const atc::io::RunRow& row = in.runs()[k];
    atc::analysis::JudgeCompleteness(
        atc::analysis::ImpliedSamples(in.time(), std::string(row.status) == "ok", row.t_end), &v);
  }
}

void Readers(const std::string& path, const std::string& out) {
  const atc::io::RunFileReader in(path);
  atc::experiment::Config base;
  atc::experiment::ApplyIni(base, in.meta().config, path + ":/config");
  atc::experiment::Validate(base);
  if (in.meta().draw_names != atc::experiment::DrawNames(base)) return;
  // run --from: the first run's configuration.
  if (!in.runs().empty()) {
    const atc::experiment::Config c = atc::experiment::StoredRunConfig(base, in.meta().draw_names, in.draws(0));
    atc::experiment::Validate(c);
  }
  Analyze(in, base);
  // merge: the rows, then the merge of this one file into a whole sweep.
  long rows = 0;
  atc::io::ScanRuns(path, [&](const atc::io::RunRow&, const std::vector<double>&) { ++rows; });
  const long runs = in.meta().sweep_runs;
  if (runs <= 0 || runs > 64 || rows != runs) return;
  std::vector<long> all(static_cast<size_t>(runs));
  for (long r = 0; r < runs; ++r) all[static_cast<size_t>(r)] = r;
  atc::io::MergeSweepFiles({path}, out, "sweep", all, "fuzz", true);
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  if (size > (1u << 17)) return 0;
  static const std::string dir = ScratchDir();
  // libFuzzer's -timeout reports a hang (SIGALRM): atc's own metadata deadline would take it over.
  static const bool no_deadline = (atc::io::SetReadDeadlineSeconds(0), true);
  (void)no_deadline;
  const std::string path = dir + "/in.h5", out = dir + "/out.h5";
  WriteFile(path, data, size);
  try {
    Readers(path, out);
  } catch (const atc::io::FileError&) {
  } catch (const atc::experiment::ConfigError&) {
  }
  ::unlink(out.c_str());
  return 0;
}
