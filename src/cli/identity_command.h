#pragma once
/// @file
/// Internal to layer 9 (cli): `atc sweep ... --check-output` (identity_command.cc), the question
/// the Slurm scripts ask atc before they skip, resume or merge a shard (docs/slurm.md).

#include <string>
#include <vector>

#include "atc/io/hdf5_file.h"

namespace atc::cli {

/// Whether `output` belongs to the sweep `meta` describes (its configuration hash, seed, runs,
/// shard and kind: the rule of `atc sweep --resume`), without running anything. Prints one word
/// on stdout and returns 0: "finished" (output is this sweep's complete file: its runs are
/// `expected`, in order), "partial" (output.parts holds batches of this sweep only: --resume
/// finishes it) or "absent" (neither exists). Otherwise (another sweep's file or batches, a file
/// atc cannot read, missing runs) one line on stderr naming both identities, and 2.
int CheckSweepOutput(const std::string& output, const io::FileMeta& meta, const std::vector<long>& expected);

}  // namespace atc::cli
