// LD_PRELOAD shim for the reliability tests (io_names_test.cc): getpid() returns ATC_TEST_PID
// (default 4242), as in a PID namespace (Docker, Podman, Apptainer, Kubernetes), where every
// process started the same way gets the same PID. glibc's getpid is a plain call (no caching
// since 2.25), so the shim answers every call atc makes. Test-only: never linked into atc.
#include <sys/types.h>

#include <cstdlib>

extern "C" pid_t getpid() {
  const char* v = std::getenv("ATC_TEST_PID");
  return v ? static_cast<pid_t>(std::atoi(v)) : static_cast<pid_t>(4242);
}
