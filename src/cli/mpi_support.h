#pragma once
/// @file
/// Layer 9 (cli): the little MPI that `atc sweep` needs, compiled in for `atc-mpi` only
/// (ATC_WITH_MPI; `atc` refuses to run as one of several MPI processes). MPI is initialised only when the
/// process was started by an MPI launcher (mpirun/mpiexec, Slurm's srun), so a plain `atc`
/// never touches it. Without MPI support compiled in, every call is the one-process answer.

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

}  // namespace atc::cli::mpi
