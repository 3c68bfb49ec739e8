// `atc run`'s file: a simulation written as it is made. The one io function that drives the
// simulator (the composition of experiment::Simulator and RunFileWriter that atc run, the
// benchmarks and the io tests share).
#include "atc/io/hdf5_file.h"

#include "atc/experiment/registry.h"

namespace atc::io {

void SimulateToFile(experiment::Simulator& sim, const experiment::Config& cfg, const std::string& path,
                    const WriteOptions& opt, experiment::RunResult* result,
                    const std::function<void(experiment::RunResult&)>& before_row) {
  CheckOutputPath(path, opt.force);
  PendingOutput out(path, opt.force);
  experiment::RunResult& r = *result;
  const std::vector<double> time = experiment::SampleTimes(cfg);
  const size_t N = time.size();
  const std::unique_ptr<closed_loop::Model> model = experiment::MakeModel(cfg);  // its declarations
  RunFileWriter w(out.tmp(), MakeMeta(cfg, *model, "run", opt.command_line), *model, time, 1, cfg.output.compress);
  out.Created();
  sim.Run(cfg, r);
  w.WriteSamples(r.log, 0, N);  // one write per dataset
  if (before_row) before_row(r);
  w.AppendRow(MakeRunRow(0, 0, r.summary), r.summary.figures, {});
  w.Close();
  out.Commit();
}

}  // namespace atc::io
