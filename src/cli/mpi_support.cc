#include "mpi_support.h"

#include <cstdlib>
#include <cstdint>
#include <initializer_list>
#include <vector>
#include <iostream>

#ifdef ATC_WITH_MPI
#include <mpi.h>
#endif

namespace atc::cli::mpi {
namespace {
bool g_active = false;
int g_rank = 0, g_size = 1;

#ifdef ATC_WITH_MPI
bool LaunchedByMpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS"})
    if (std::getenv(v)) return true;
  return false;
}
#else
/// The number of processes an MPI launcher started alongside this one (1 when none did).
long LauncherSize() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "MPI_LOCALNRANKS"})
    if (const char* s = std::getenv(v)) {
      const long n = std::strtol(s, nullptr, 10);
      if (n > 1) return n;
    }
  return 1;
}
#endif
}  // namespace

void Init(int* argc, char*** argv) {
#ifdef ATC_WITH_MPI
  if (!LaunchedByMpi()) return;
  int provided = 0;
  MPI_Init_thread(argc, argv, MPI_THREAD_FUNNELED, &provided);
  MPI_Comm_rank(MPI_COMM_WORLD, &g_rank);
  MPI_Comm_size(MPI_COMM_WORLD, &g_size);
  g_active = true;
#else
  (void)argc;
  (void)argv;
  // Every process of `mpirun -n K atc` would run the whole sweep: say which executable to use.
  if (const long n = LauncherSize(); n > 1) {
    std::cerr << "atc: error: started as one of " << n
              << " MPI processes, but this atc is built without MPI: run atc-mpi under mpirun\n";
    std::exit(2);
  }
#endif
}

void Finalize() {
#ifdef ATC_WITH_MPI
  if (g_active) MPI_Finalize();
  g_active = false;
#endif
}

bool active() { return g_active; }
int rank() { return g_rank; }
int size() { return g_size; }

void Barrier() {
#ifdef ATC_WITH_MPI
  if (g_active) MPI_Barrier(MPI_COMM_WORLD);
#endif
}

int Broadcast(int value) {
#ifdef ATC_WITH_MPI
  if (g_active) MPI_Bcast(&value, 1, MPI_INT, 0, MPI_COMM_WORLD);
#endif
  return value;
}

long SumAll(long value) {
#ifdef ATC_WITH_MPI
  long out = value;
  if (g_active) MPI_Allreduce(&value, &out, 1, MPI_LONG, MPI_SUM, MPI_COMM_WORLD);
  return out;
#else
  return value;
#endif
}

void OrAll(std::vector<uint64_t>& words) {
#ifdef ATC_WITH_MPI
  if (g_active && !words.empty()) {
    static_assert(sizeof(unsigned long long) == sizeof(uint64_t), "MPI_UNSIGNED_LONG_LONG is 64 bits");
    MPI_Allreduce(MPI_IN_PLACE, words.data(), static_cast<int>(words.size()), MPI_UNSIGNED_LONG_LONG, MPI_BOR,
                  MPI_COMM_WORLD);
  }
#else
  (void)words;
#endif
}

}  // namespace atc::cli::mpi
