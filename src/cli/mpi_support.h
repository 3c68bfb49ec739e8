#pragma once
/// @file
/// Layer 9 (cli): the little MPI that `atc sweep` needs, compiled in for `atc-mpi` only
/// (ATC_WITH_MPI; `atc` refuses to run as one of several MPI processes). MPI is initialised only when the
/// process was started by an MPI launcher (mpirun/mpiexec, Slurm's srun), so a plain `atc`
/// never touches it. Without MPI support compiled in, every call is the one-process answer.

#include <cstdint>
#include <vector>

namespace atc::cli::mpi {

/// Initialises MPI if launched by mpirun (or the like). Call once, first thing in main.
void Init(int* argc, char*** argv);
void Finalize();
bool active();
int rank();
int size();
void Barrier();
/// Rank 0's value, everywhere.
int Broadcast(int value);
/// The sum over ranks, everywhere.
long SumAll(long value);
/// The bitwise OR over ranks of each word, everywhere (atc tune: each rank fills its own draws'
/// words, the others are zero, so the result is every rank's words exactly).
void OrAll(std::vector<uint64_t>& words);

}  // namespace atc::cli::mpi
