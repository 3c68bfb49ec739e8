#pragma once
// Outputs that appear whole or not at all, and the checks made before one is written.
//
// Every file atc writes for the user (a run, a merged sweep, a JSON report, a sweep's batch) is
// written under a temporary name beside its final name and renamed into place when complete.
// PendingOutput is that pattern in one place: it picks the temporary name, deletes the temporary
// file on every way out that is not Commit() (an exception, a return, SIGINT/SIGTERM/SIGHUP),
// and never deletes an entry it did not create.
#include <stdexcept>
#include <string>
#include <vector>

namespace atc::io {

/// A file that cannot be read, written or trusted. Exit code 2 when it is the user's input.
class FileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Writing an output failed (disk full, a file size limit, an I/O error): exit code 1, since the
/// input was fine. Publish and the run-file writer throw it.
class WriteError : public FileError {
 public:
  using FileError::FileError;
};

/// Refuses (FileError) an output path whose folder is missing or not writable, or that exists
/// already unless force is set. Call before simulating, so bad input costs nothing.
/// `option` names the setting in messages ("--output", "--json").
void CheckOutputPath(const std::string& path, bool force, const std::string& option = "--output");

/// Refuses (FileError) an output that is one of the inputs: the same file (device and inode),
/// also through a symbolic or hard link. --force replaces an output, never an input.
void RefuseInputAsOutput(const std::string& output, const std::vector<std::string>& inputs,
                         const std::string& option = "--output");

/// A temporary name beside `path` at which nothing exists yet: PATH.tmp-NONCE, NONCE 16 random
/// hex digits (getrandom), never the PID: in a PID namespace (Docker, Podman, Apptainer,
/// Kubernetes) every atc has the same PID, so a killed one's leftovers would hold the next one's
/// name. Fits NAME_MAX (SiblingName). Never deleted unless created.
std::string TemporaryName(const std::string& path);

/// 16 hex digits from getrandom(2) (or, if the kernel has no entropy yet, from the clock, an
/// address and a counter): a name part that no other process, or earlier run, picks.
std::string RandomNonce();

/// `path` + `suffix`, its file name shortened (never the folder) so that name and suffix fit
/// NAME_MAX: a user's legal name of up to 255 bytes gets a temporary name of its own.
std::string SiblingName(const std::string& path, const std::string& suffix);
/// The same for a name that must be found again from `path` alone (a sweep's parts folder): when
/// it is shortened, a hash of the whole file name keeps two long names that begin alike apart.
std::string DerivedName(const std::string& path, const std::string& suffix);

/// A path as messages quote it: one over ~450 bytes shortened in the middle, so that its file
/// name and the reason after it stay on the message's one line (whose control bytes the CLI's
/// error printer escapes; text printed otherwise goes through experiment::ShowValue too).
std::string ShowPath(const std::string& path);

/// Moves a finished temporary file onto its final name; without force it never replaces a file.
/// On failure the temporary file is deleted and FileError names `path`.
void Publish(const std::string& tmp, const std::string& path, bool force);

/// One output in the making. Typical use:
///   PendingOutput out(path, force);            // out.tmp() is a name nothing holds
///   Write(out.tmp()); out.Created();           // or: int fd = out.CreateExclusive();
///   ...; out.Commit();                         // renamed onto `path`
/// Until Commit(), the destructor deletes the temporary file if Created() was called, and a
/// SIGINT, SIGTERM or SIGHUP (once RemovePendingOutputsOnSignals() is installed) deletes whatever
/// is at the temporary name: nothing was there when the name was chosen, and it carries a random
/// nonce.
class PendingOutput {
 public:
  /// `tmp`, when given, is a fixed name of atc's own (inside a sweep's parts folder), replaced
  /// if a regular file is there (left by a killed process); otherwise TemporaryName(path).
  explicit PendingOutput(std::string path, bool force, std::string tmp = "");
  ~PendingOutput();
  PendingOutput(const PendingOutput&) = delete;
  PendingOutput& operator=(const PendingOutput&) = delete;

  const std::string& path() const { return path_; }
  const std::string& tmp() const { return tmp_; }
  /// The caller has created the temporary file (e.g. H5Fcreate with H5F_ACC_EXCL): it is ours.
  void Created();
  /// Creates the temporary file (O_EXCL: an entry there, a link included, is never written
  /// through), marks it created and returns its descriptor (FileError on failure).
  int CreateExclusive();
  /// Renames the temporary file onto path() (Publish); afterwards nothing is deleted.
  void Commit();

 private:
  std::string path_, tmp_;
  bool force_ = false, created_ = false, committed_ = false;
  int slot_ = -1;  // in the process-wide list the signal handler reads
};

/// Installs handlers for SIGINT, SIGTERM and SIGHUP that delete every created, uncommitted
/// PendingOutput's temporary file and then end the process with that signal (exit status
/// 128 + signal, as without the handler). A signal the parent process ignores (nohup's SIGHUP,
/// SIGINT for a background job of a shell) stays ignored. Commands that stop cleanly on a signal (sweep)
/// install their own handlers over these for their duration.
void RemovePendingOutputsOnSignals();

/// Writes text to path through a PendingOutput (whole or not at all; an existing path only with
/// force). Throws WriteError naming the path if a write fails. For the small text outputs of the
/// commands (atc sens --json, atc tune's T.ini and --json).
void WriteTextFile(const std::string& path, const std::string& text, bool force);

}  // namespace atc::io
