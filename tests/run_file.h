#pragma once
// A run file read back whole, for tests (small files only): every block and channel as a
// dataset of shape (R, N[, k]) keyed by name, as h5py would see /trajectories and /channels.

#include <limits>
#include <map>
#include <string>
#include <vector>

#include "atc/io/hdf5_file.h"

namespace atc::testing {

struct Dataset {
  std::vector<size_t> shape;
  std::vector<double> data;
};

struct RunFile {
  std::map<std::string, std::string> attributes;  ///< string attributes of /
  io::FileMeta meta;
  std::string config;
  std::vector<double> time;
  std::map<std::string, Dataset> trajectories;  ///< blocks and channels by name
  std::vector<io::RunRow> runs;
  std::vector<std::vector<double>> draws;    ///< per run
  std::vector<std::vector<double>> figures;  ///< per run, named by meta.figure_names
  /// Figure `name` of run slot r (NaN if the file has none of that name).
  double Figure(size_t r, const std::string& name) const {
    for (size_t i = 0; i < meta.figure_names.size(); ++i)
      if (meta.figure_names[i] == name) return figures[r][i];
    return std::numeric_limits<double>::quiet_NaN();
  }
};

inline RunFile ReadRunFile(const std::string& path) {
  const io::RunFileReader r(path);
  RunFile f;
  f.attributes = r.attributes();
  f.meta = r.meta();
  f.config = r.meta().config;
  f.time = r.time();
  f.runs = r.runs();
  const size_t R = f.runs.size(), N = f.time.size();
  for (size_t k = 0; k < R; ++k) {
    f.draws.push_back(r.draws(k));
    f.figures.push_back(r.figures(k));
  }
  if (!r.has_trajectories()) return f;
  auto shape = [&](const closed_loop::Slice& s) {
    std::vector<size_t> sh{R, N};
    if (s.size > 1) sh.push_back(static_cast<size_t>(s.size));
    return sh;
  };
  for (const closed_loop::Slice& s : r.blocks()) f.trajectories[s.name].shape = shape(s);
  for (const closed_loop::Slice& s : r.channels()) f.trajectories[s.name].shape = shape(s);
  experiment::SampleLog log;
  for (size_t k = 0; k < R; ++k) {
    r.ReadSamples(k, &log);
    for (int n = 0; n < log.samples(); ++n) {
      for (const closed_loop::Slice& s : r.blocks()) {
        std::vector<double>& d = f.trajectories[s.name].data;
        d.insert(d.end(), log.state(n) + s.offset, log.state(n) + s.offset + s.size);
      }
      for (const closed_loop::Slice& s : r.channels()) {
        std::vector<double>& d = f.trajectories[s.name].data;
        d.insert(d.end(), log.channel(n) + s.offset, log.channel(n) + s.offset + s.size);
      }
    }
  }
  return f;
}

}  // namespace atc::testing
