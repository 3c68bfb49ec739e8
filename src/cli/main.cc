// atc: the command-line entry point. Dispatches to the commands of src/cli/commands.h.
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstring>
#include <exception>
#include <iostream>
#include <streambuf>
#include <string>
#include <vector>

#include "atc/io/output_file.h"
#include "atc/version.h"
#include "commands.h"
#include "mpi_support.h"

namespace {

constexpr const char* kUsage =
    "atc " ATC_VERSION ": adaptive task-space control testbed (Yih & Wu 2020)\n"
    "\n"
    "usage: atc <command> [options]\n"
    "\n"
    "commands:\n"
    "  run     simulate one closed loop and write its HDF5 file\n"
    "          atc run --config FILE --output OUT.h5 [--force] [--allow-unstable-gains]\n"
    "                  [--section.key=value ...]\n"
    "          atc run --from SWEEP.h5 --run K --output ONE.h5     (replay one run of a sweep)\n"
    "  sweep   Monte Carlo over the [sweep] section, on threads and MPI ranks, resumable\n"
    "          atc sweep --config FILE --output OUT.h5 [--runs N] [--seed S] [--threads T]\n"
    "                    [--resume] [--force] [--shard I/K] [--section.key=value ...]\n"
    "  merge   join the shards of a sweep: atc merge OUT.h5 SHARD.h5...\n"
    "  analyze verify the Lyapunov argument run by run from a file's stored states\n"
    "          atc analyze FILE.h5 [--json OUT.json] [--runs LIST] [--audit K] [--threads T]\n"
    "  law     a control law of one's own, built as a module (docs/writing-a-law.md)\n"
    "          atc law new NAME --dir DIR [--from LAW] | atc law build DIR | atc law check NAME\n"
    "  sens    a run's costs and their gradients by forward sensitivities\n"
    "          atc sens --config FILE --params K1,K2,... [--costs C1,...] [--json OUT.json]\n"
    "                   [--output OUT.h5] [--check-gradient] [--section.key=value ...]\n"
    "  tune    tune gains over a sweep's draws (NLopt, sensitivities), held-out check, T.h5 + T.ini\n"
    "          atc tune --config FILE --output T.h5 [--json T.json] [--threads N] [--resume]\n"
    "\n"
    "  atc <command> --help   the command's options and every configuration key\n"
    "  atc --version          version and git commit\n"
    "\n"
    "exit codes: 0 success, 1 other error, 2 bad input (nothing written), 3 a run failed,\n"
    "            4 a run failed a Lyapunov check\n";

/// std::cout's buffer: writes to file descriptor 1 and keeps the first error. iostreams drop a
/// failed write silently, so `atc run ... > /dev/full` exited 0 with its summary lost; main()
/// reports a lost output (exit 1, one line on stderr).
class CheckedStdout : public std::streambuf {
 public:
  CheckedStdout() { setp(buf_, buf_ + sizeof buf_); }
  /// errno of the first failed write, 0 if none.
  int error() const { return error_; }

 protected:
  int overflow(int ch) override {
    if (!Drain()) return traits_type::eof();
    if (ch != traits_type::eof()) {
      *pptr() = static_cast<char>(ch);
      pbump(1);
    }
    return traits_type::not_eof(ch);
  }
  int sync() override { return Drain() ? 0 : -1; }

 private:
  bool Drain() {
    const char* p = pbase();
    size_t n = static_cast<size_t>(pptr() - pbase());
    setp(buf_, buf_ + sizeof buf_);
    while (n > 0) {
      const ssize_t w = ::write(STDOUT_FILENO, p, n);
      if (w < 0 && errno == EINTR) continue;
      if (w <= 0) {
        if (error_ == 0) error_ = w < 0 ? errno : EIO;
        return false;
      }
      p += w;
      n -= static_cast<size_t>(w);
    }
    return error_ == 0;
  }
  char buf_[8192];
  int error_ = 0;
};

std::string Quote(const std::string& s) {
  if (!s.empty() && s.find_first_not_of("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789-_./=,:+") ==
                        std::string::npos)
    return s;
  std::string out = "'";
  for (char c : s) out += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return out + "'";
}

}  // namespace

int Main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  std::string command_line = "atc";
  for (const std::string& a : args) command_line += " " + Quote(a);
  try {
    if (args.empty()) {
      std::cerr << "atc: error: a command is required (run, sweep, merge, analyze, sens, tune, law; see atc --help)\n";
      return atc::cli::kExitBadInput;
    }
    const std::string cmd = args.front();
    const std::vector<std::string> rest(args.begin() + 1, args.end());
    if (cmd == "--help" || cmd == "-h" || cmd == "help") {
      std::cout << kUsage;
      return atc::cli::kExitOk;
    }
    if (cmd == "--version") {
      std::cout << "atc " << ATC_VERSION << " (" << ATC_GIT_COMMIT << ")\n";
      return atc::cli::kExitOk;
    }
    // Only a sweep shares its work among MPI ranks; run, merge and analyze under
    // `mpirun -n K` (K > 1) had every rank do the whole job and write the same output.
    if ((cmd == "run" || cmd == "merge" || cmd == "analyze" || cmd == "sens" || cmd == "law") && atc::cli::mpi::size() > 1) {
      if (atc::cli::mpi::rank() == 0)
        std::cerr << "atc: error: atc " << cmd << " is one process; under mpirun it needs -n 1 (" << atc::cli::mpi::size()
                  << " ranks were started); only atc sweep shares its runs among ranks\n";
      return atc::cli::kExitBadInput;
    }
    // Ctrl-C, SIGTERM or SIGHUP while a run, merge or JSON report is being written delete its
    // temporary file (OUT.tmp-NONCE) and then end the process with that signal. A sweep has its
    // own handlers (it stops cleanly, keeping its finished batches for --resume).
    if (cmd != "sweep") atc::io::RemovePendingOutputsOnSignals();
    if (cmd == "run") return atc::cli::RunCommand(rest, command_line);
    if (cmd == "sweep") return atc::cli::SweepCommand(rest, command_line);
    if (cmd == "merge") return atc::cli::MergeCommand(rest, command_line);
    if (cmd == "analyze") return atc::cli::AnalyzeCommand(rest, command_line);
    if (cmd == "sens") return atc::cli::SensCommand(rest, command_line);
    if (cmd == "tune") return atc::cli::TuneCommand(rest, command_line);
    if (cmd == "law") return atc::cli::LawCommand(rest, command_line);
    std::cerr << "atc: error: unknown command '" << atc::cli::OneLine(cmd) << "' (allowed: run, sweep, merge, analyze, sens, tune, law; see atc --help)\n";
    return atc::cli::kExitBadInput;
  } catch (const std::exception& e) {
    std::cerr << "atc: error: " << atc::cli::OneLine(e.what()) << "\n";
    return atc::cli::kExitError;
  }
}

int main(int argc, char** argv) {
  // A file size limit (ulimit -f) must make write() fail with EFBIG, which is reported, rather
  // than kill the process before it can say anything.
  std::signal(SIGXFSZ, SIG_IGN);
  // A closed stdout or stderr (`atc run ... | true`, `2>&1 | head -c1`) must not kill the process
  // (exit 141, the verdict lost, a sweep dead at its next progress line): writes then fail with
  // EPIPE, which iostreams and stdio absorb, and the verdict stays in the exit code.
  std::signal(SIGPIPE, SIG_IGN);
  CheckedStdout out;
  std::streambuf* const original = std::cout.rdbuf(&out);
  if (isatty(STDOUT_FILENO)) std::cout.setf(std::ios::unitbuf);  // a terminal sees each line at once
  atc::cli::mpi::Init(&argc, &argv);
  int code = Main(argc, argv);
  std::cout.flush();
  std::cout.rdbuf(original);
  // Output that could not be written (a full disk, > /dev/full, an I/O error) is a failure of the
  // command: exit 1 if it had succeeded (a nonzero code says more, and is kept). A reader that
  // closed the pipe (`atc run ... | head -1`, EPIPE) stopped reading by choice: the code is kept.
  if (out.error() != 0 && out.error() != EPIPE) {
    std::cerr << "atc: error: writing to stdout failed (" << std::strerror(out.error()) << "): the output is lost\n";
    if (code == atc::cli::kExitOk) code = atc::cli::kExitError;
  }
  atc::cli::mpi::Finalize();
  return code;
}
