// `atc tune`'s engine (experiment/tune.h): evaluations as sweeps over the training draws with
// sensitivities, reduced in draw order; NLopt (its C API) over ln(p / p0); the journal that
// --resume replays; the held-out draws at the start and the result.
#include "atc/experiment/tune.h"

#include <nlopt.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <fstream>
#include <limits>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <thread>

#include "atc/experiment/registry.h"
#include "atc/experiment/sweep.h"
#include "config_internal.h"

namespace atc::experiment {
namespace {

constexpr double kFeasibleTol = 1e-8;  // a constraint counts as held at g <= this
constexpr size_t kStatusWords = 6;     // a status of up to 48 bytes, exchanged as words

double ThreadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

uint64_t Bits(double v) {
  uint64_t u = 0;
  std::memcpy(&u, &v, sizeof(u));
  return u;
}
double FromBits(uint64_t u) {
  double v = 0;
  std::memcpy(&v, &u, sizeof(v));
  return v;
}
void PutStatus(const std::string& s, uint64_t* w) {
  char buf[kStatusWords * 8] = {0};
  std::memcpy(buf, s.data(), std::min(s.size(), sizeof(buf) - 1));
  std::memcpy(w, buf, sizeof(buf));
}
std::string GetStatus(const uint64_t* w) {
  char buf[kStatusWords * 8 + 1] = {0};
  std::memcpy(buf, w, kStatusWords * 8);
  return std::string(buf);
}

/// body(i) for i in [0, n) on min(threads, n) threads; the first exception is rethrown.
void ForEachIndex(size_t n, int threads, const std::function<void(size_t, int)>& body) {
  const int t = static_cast<int>(std::max<size_t>(1, std::min<size_t>(static_cast<size_t>(std::max(threads, 1)), n)));
  std::atomic<size_t> next{0};
  std::exception_ptr error;
  std::mutex m;
  auto work = [&](int worker) {
    for (;;) {
      const size_t i = next.fetch_add(1);
      if (i >= n) return;
      try {
        body(i, worker);
      } catch (...) {
        std::lock_guard<std::mutex> lock(m);
        if (!error) error = std::current_exception();
        next.store(n);
        return;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int w = 1; w < t; ++w) pool.emplace_back(work, w);
  work(0);
  for (std::thread& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

uint64_t SplitMix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

std::string Hex(double v) {
  char buf[40];
  std::snprintf(buf, sizeof(buf), "%a", v);
  return buf;
}

uint64_t Fnv(const std::string& s) {
  uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : s) h = (h ^ c) * 1099511628211ULL;
  return h;
}

/// One draw's raw result: its status, the requested costs' values and gradients (C x P).
struct DrawResult {
  std::string status = status::kOk;
  double cpu = 0.0;
  std::vector<double> values, gradients;
};

class Engine {
 public:
  Engine(const Config& base, const TuneSettings& s, const TuneOptions& o) : s_(s), o_(o) {
    P_ = s.parameters.size();
    cost_names_ = TuneCostNames(s);
    C_ = cost_names_.size();
    constraint_names_ = TuneConstraintNames(base, s);
    base_ = base;
    // With the gain condition a constraint, the optimizer may step outside it; those points are
    // evaluated (and steered back), not refused as invalid configurations.
    if (s.gain_margin >= 0.0) base_.allow_unstable_gains = true;
    p0_.resize(P_);
    for (size_t i = 0; i < P_; ++i) p0_[i] = GetParameter(base_, s.parameters[i]);
    req_.parameters = s.parameters;
    req_.costs = cost_names_;
    req_.cost_from = s.cost_from;
    if (s.det_margin > 0.0) req_.det_d0 = s.det_margin;
    for (size_t k = 0; k < C_; ++k) {
      for (const auto& [n, w] : s.weights)
        if (n == cost_names_[k]) weight_.push_back({k, w});
      if (cost_names_[k] == "effort") effort_at_ = k;
      if (cost_names_[k] == "torque_excess") torque_at_ = k;
      if (cost_names_[k] == "det_margin") det_at_ = k;
    }
  }

  const std::vector<double>& p0() const { return p0_; }
  const std::vector<std::string>& constraint_names() const { return constraint_names_; }

  // ---- the transform u <-> p
  std::vector<double> ToP(const std::vector<double>& u) const {
    std::vector<double> p(P_);
    for (size_t i = 0; i < P_; ++i)
      p[i] = s_.log_transform[i] ? p0_[i] * std::exp(u[i]) : p0_[i] + u[i] * (s_.upper[i] - s_.lower[i]);
    // The bounds hold exactly (exp and the rounding may step a last bit outside).
    for (size_t i = 0; i < P_; ++i) p[i] = std::min(std::max(p[i], s_.lower[i]), s_.upper[i]);
    return p;
  }
  double DpDu(size_t i, double p) const { return s_.log_transform[i] ? p : s_.upper[i] - s_.lower[i]; }
  void Bounds(std::vector<double>* lo, std::vector<double>* hi) const {
    lo->resize(P_);
    hi->resize(P_);
    for (size_t i = 0; i < P_; ++i) {
      if (s_.log_transform[i]) {
        (*lo)[i] = std::log(s_.lower[i] / p0_[i]);
        (*hi)[i] = std::log(s_.upper[i] / p0_[i]);
      } else {
        (*lo)[i] = (s_.lower[i] - p0_[i]) / (s_.upper[i] - s_.lower[i]);
        (*hi)[i] = (s_.upper[i] - p0_[i]) / (s_.upper[i] - s_.lower[i]);
      }
    }
  }

  // ---- preparation
  void PrepareReference() {
    Config nominal = base_;
    nominal.sweep = SweepConfig{};
    SensitivityEvaluator ev;
    ev.Prepare(nominal, req_);
    const SensitivityResult& r = ev.Evaluate(p0_, false);
    if (!r.ok())
      throw ConfigError("tune: the start stops on the nominal estimates (" + r.status + ": " + r.message +
                        "), so the cost cannot be normalized; start from gains that run");
    reference_.resize(C_);
    for (size_t k = 0; k < C_; ++k) reference_[k] = r.costs[k].value;
    for (const auto& [k, w] : weight_)
      if (!(reference_[k] > 0.0))
        throw ConfigError("tune.weights: " + cost_names_[k] + " is " + detail::FormatDouble(reference_[k]) +
                          " at the start on the nominal estimates, so it cannot be normalized (weight a cost that is > 0 there)");
    effort0_ = reference_[effort_at_];
    if (!(effort0_ > 0.0)) throw ConfigError("tune: the start's effort is 0 on the nominal estimates");
    // What a sensitivity solve costs in value-only solves (the bare solve and the quadratures),
    // measured here at the start on the nominal estimates, interleaved, the least of three each
    // (thread CPU time): the exchange rate of "equal compute" (docs/tuning.md).
    double best_value = HUGE_VAL, best_gradient = HUGE_VAL;
    for (int rep = 0; rep < 3; ++rep) {
      const double t0 = ThreadCpuSeconds();
      ev.Evaluate(p0_, false);
      const double t1 = ThreadCpuSeconds();
      ev.Evaluate(p0_, true);
      const double t2 = ThreadCpuSeconds();
      best_value = std::min(best_value, t1 - t0);
      best_gradient = std::min(best_gradient, t2 - t1);
    }
    cost_ratio_ = best_value > 0.0 ? best_gradient / best_value : std::nan("");
  }
  double cost_ratio() const { return cost_ratio_; }
  const std::vector<double>& reference() const { return reference_; }
  double effort0() const { return effort0_; }

  void PrepareTraining() {
    const size_t N = static_cast<size_t>(s_.draws);
    train_.resize(N);
    train_error_.assign(N, "");
    for (size_t d = 0; d < N; ++d) {
      if (!Mine(d)) continue;
      Draws draws;
      try {
        const Config c = DrawRun(base_, static_cast<long>(d), &draws);
        auto ev = std::make_unique<SensitivityEvaluator>();
        ev->Prepare(c, req_);
        train_[d] = std::move(ev);
      } catch (const ConfigError& e) {
        train_error_[d] = status::kInvalidConfig;  // recorded as a failed draw at every evaluation
      }
    }
  }

  // ---- one evaluation: the sweep over the training draws
  TuneEvaluation Evaluate(const std::vector<double>& u, bool with_gradient, int start) {
    const size_t N = train_.size();
    const std::vector<double> p = ToP(u);
    const size_t row = RowWords(with_gradient);
    std::vector<uint64_t> words(N * row, 0);
    std::vector<size_t> local;
    for (size_t d = 0; d < N; ++d)
      if (Mine(d)) local.push_back(d);
    ForEachIndex(local.size(), o_.threads, [&](size_t i, int) {
      const size_t d = local[i];
      DrawResult r;
      const double t0 = ThreadCpuSeconds();
      if (!train_[d]) {
        r.status = train_error_[d];
      } else {
        const SensitivityResult& sr = train_[d]->Evaluate(p, with_gradient);
        r.status = sr.status;
        for (const CostValue& c : sr.costs) {
          r.values.push_back(c.value);
          if (with_gradient) r.gradients.insert(r.gradients.end(), c.gradient.begin(), c.gradient.end());
        }
      }
      r.cpu = ThreadCpuSeconds() - t0;
      Pack(r, with_gradient, words.data() + d * row);
    });
    if (o_.exchange) o_.exchange(words);
    std::vector<DrawResult> all(N);
    for (size_t d = 0; d < N; ++d) all[d] = Unpack(words.data() + d * row, with_gradient);
    return Reduce(all, u, p, with_gradient, start);
  }

  // ---- the held-out draws at two points
  void Holdout(const std::vector<double>& p_start, const std::vector<double>& p_result, TuneResult* out) {
    const size_t M = static_cast<size_t>(s_.holdout);
    Config hb = base_;
    hb.sweep.seed = s_.holdout_seed;
    hb.sweep.runs = s_.holdout;
    const size_t row = 2 * kStatusWords + 2 * C_;
    std::vector<uint64_t> words(M * row, 0);
    std::vector<size_t> local;
    for (size_t d = 0; d < M; ++d)
      if (Mine(d)) local.push_back(d);
    std::vector<std::unique_ptr<SensitivityEvaluator>> evs(static_cast<size_t>(std::max(o_.threads, 1)));
    for (auto& e : evs) e = std::make_unique<SensitivityEvaluator>();
    ForEachIndex(local.size(), o_.threads, [&](size_t i, int worker) {
      const size_t d = local[i];
      uint64_t* w = words.data() + d * row;
      std::vector<double> nan(C_, std::nan(""));
      bool prepared = true;
      try {
        Draws draws;
        evs[worker]->Prepare(DrawRun(hb, static_cast<long>(d), &draws), req_);
      } catch (const ConfigError&) {
        prepared = false;
      }
      for (int which = 0; which < 2; ++which) {
        std::string st = status::kInvalidConfig;
        std::vector<double> v = nan;
        if (prepared) {
          const SensitivityResult& r = evs[worker]->Evaluate(which == 0 ? p_start : p_result, false);
          st = r.status;
          if (r.ok())
            for (size_t k = 0; k < C_; ++k) v[k] = r.costs[k].value;
        }
        PutStatus(st, w + which * kStatusWords);
        for (size_t k = 0; k < C_; ++k) w[2 * kStatusWords + which * C_ + k] = Bits(v[k]);
      }
    });
    if (o_.exchange) o_.exchange(words);
    out->holdout.clear();
    std::vector<double> cs, cr;
    for (size_t d = 0; d < M; ++d) {
      const uint64_t* w = words.data() + d * row;
      HoldoutRow h;
      h.draw = static_cast<long>(d);
      h.start_status = GetStatus(w);
      h.result_status = GetStatus(w + kStatusWords);
      for (size_t k = 0; k < C_; ++k) {
        h.start_terms.push_back(FromBits(w[2 * kStatusWords + k]));
        h.result_terms.push_back(FromBits(w[2 * kStatusWords + C_ + k]));
      }
      h.start_cost = DrawCost(h.start_status == status::kOk, h.start_terms);
      h.result_cost = DrawCost(h.result_status == status::kOk, h.result_terms);
      out->holdout_start_failures += h.start_status != status::kOk;
      out->holdout_result_failures += h.result_status != status::kOk;
      cs.push_back(h.start_cost);
      cr.push_back(h.result_cost);
      out->holdout.push_back(h);
    }
    std::vector<size_t> idx;
    out->holdout_start_mean = Mean(cs);
    out->holdout_result_mean = Mean(cr);
    out->holdout_start_cost = Aggregate(cs, &idx);
    out->holdout_result_cost = Aggregate(cr, &idx);
  }

  double Mean(const std::vector<double>& c) const {
    double sum = 0.0;
    for (double v : c) sum += v;
    return c.empty() ? std::nan("") : sum / static_cast<double>(c.size());
  }

 private:
  bool Mine(size_t d) const { return static_cast<int>(d % static_cast<size_t>(o_.ranks)) == o_.rank; }
  size_t RowWords(bool with_gradient) const { return kStatusWords + 1 + C_ + (with_gradient ? C_ * P_ : 0); }
  void Pack(const DrawResult& r, bool with_gradient, uint64_t* w) const {
    PutStatus(r.status, w);
    w[kStatusWords] = Bits(r.cpu);
    const bool ok = r.status == status::kOk;
    for (size_t k = 0; k < C_; ++k) w[kStatusWords + 1 + k] = Bits(ok ? r.values[k] : std::nan(""));
    if (with_gradient)
      for (size_t j = 0; j < C_ * P_; ++j) w[kStatusWords + 1 + C_ + j] = Bits(ok ? r.gradients[j] : 0.0);
  }
  DrawResult Unpack(const uint64_t* w, bool with_gradient) const {
    DrawResult r;
    r.status = GetStatus(w);
    r.cpu = FromBits(w[kStatusWords]);
    for (size_t k = 0; k < C_; ++k) r.values.push_back(FromBits(w[kStatusWords + 1 + k]));
    if (with_gradient)
      for (size_t j = 0; j < C_ * P_; ++j) r.gradients.push_back(FromBits(w[kStatusWords + 1 + C_ + j]));
    return r;
  }

  /// c_d from the raw terms (penalty for a draw that stopped).
  double DrawCost(bool ok, const std::vector<double>& v) const {
    if (!ok) return s_.penalty;
    double c = 0.0;
    for (const auto& [k, w] : weight_) c += w * v[k] / reference_[k];
    if (s_.torque == TuneSettings::Torque::kPenalty) c += s_.torque_weight * v[torque_at_] / effort0_;
    return c;
  }
  /// The aggregate of the c_d, and in *used the draws it averages (in the order summed).
  double Aggregate(const std::vector<double>& c, std::vector<size_t>* used) const {
    used->clear();
    const size_t N = c.size();
    if (N == 0) return std::nan("");
    if (s_.cvar_alpha <= 0.0) {
      for (size_t d = 0; d < N; ++d) used->push_back(d);
    } else {
      std::vector<size_t> order(N);
      for (size_t d = 0; d < N; ++d) order[d] = d;
      std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return c[a] > c[b]; });
      const size_t k = std::max<size_t>(1, static_cast<size_t>(std::ceil(s_.cvar_alpha * static_cast<double>(N) - 1e-12)));
      used->assign(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(std::min(k, N)));
      std::sort(used->begin(), used->end());  // summed in draw order
    }
    double sum = 0.0;
    for (size_t d : *used) sum += c[d];
    return sum / static_cast<double>(used->size());
  }

  TuneEvaluation Reduce(const std::vector<DrawResult>& all, const std::vector<double>& u, const std::vector<double>& p,
                        bool with_gradient, int start) const {
    const size_t N = all.size();
    TuneEvaluation e;
    e.start = start;
    e.with_gradient = with_gradient;
    e.u = u;
    e.p = p;
    std::vector<double> c(N);
    std::vector<std::vector<double>> g(N, std::vector<double>(P_, 0.0));
    for (size_t d = 0; d < N; ++d) {
      const DrawResult& r = all[d];
      const bool ok = r.status == status::kOk;
      e.cpu_seconds += r.cpu;
      if (!ok) {
        ++e.failed;
        e.failures.push_back(std::to_string(d) + ":" + r.status);
      }
      c[d] = DrawCost(ok, r.values);
      if (with_gradient && ok) {
        for (size_t i = 0; i < P_; ++i) {
          double gi = 0.0;
          for (const auto& [k, w] : weight_) gi += w * r.gradients[k * P_ + i] / reference_[k];
          if (s_.torque == TuneSettings::Torque::kPenalty) gi += s_.torque_weight * r.gradients[torque_at_ * P_ + i] / effort0_;
          g[d][i] = gi;
        }
      }
    }
    std::vector<size_t> used;
    e.cost = Aggregate(c, &used);
    if (with_gradient) {
      e.gradient.assign(P_, 0.0);
      for (size_t i = 0; i < P_; ++i) {
        double sum = 0.0;
        for (size_t d : used) sum += g[d][i];
        e.gradient[i] = sum / static_cast<double>(used.size());
      }
    }
    // Constraints: the law's (analytic), then the simulated ones (means over the draws that ran).
    if (s_.gain_margin >= 0.0) {
      Config at = base_;
      for (size_t i = 0; i < P_; ++i) SetParameter(at, s_.parameters[i], p[i]);
      const GainConstraintValues gc = LawGainConstraints(at, s_.parameters, s_.gain_margin);
      for (size_t j = 0; j < gc.values.size(); ++j) {
        e.constraints.push_back(gc.values[j]);
        if (with_gradient) e.constraint_gradients.insert(e.constraint_gradients.end(), gc.gradients[j].begin(), gc.gradients[j].end());
      }
    }
    auto simulated = [&](size_t k, double scale, double tol) {
      double sum = 0.0;
      std::vector<double> gs(P_, 0.0);
      for (size_t d = 0; d < N; ++d) {
        if (all[d].status != status::kOk) continue;
        sum += all[d].values[k] / scale;
        if (with_gradient)
          for (size_t i = 0; i < P_; ++i) gs[i] += all[d].gradients[k * P_ + i] / scale;
      }
      e.constraints.push_back(sum / static_cast<double>(N) - tol);
      if (with_gradient)
        for (size_t i = 0; i < P_; ++i) e.constraint_gradients.push_back(gs[i] / static_cast<double>(N));
    };
    if (s_.torque == TuneSettings::Torque::kConstraint) simulated(torque_at_, effort0_, s_.torque_tol);
    if (s_.det_margin > 0.0) simulated(det_at_, base_.solver.t_final, s_.det_tol);
    return e;
  }

  TuneSettings s_;
  TuneOptions o_;
  Config base_;
  SensitivityRequest req_;
  size_t P_ = 0, C_ = 0;
  std::vector<std::string> cost_names_, constraint_names_;
  std::vector<std::pair<size_t, double>> weight_;
  size_t effort_at_ = 0, torque_at_ = 0, det_at_ = 0;
  std::vector<double> p0_, reference_;
  double effort0_ = 0.0, cost_ratio_ = 0.0;
  std::vector<std::unique_ptr<SensitivityEvaluator>> train_;
  std::vector<std::string> train_error_;
};

// ---- the journal: one line per evaluation, every number in hexadecimal floating point (exact)

std::string JournalLine(const TuneEvaluation& e) {
  std::ostringstream os;
  os << "E " << e.start << " " << (e.with_gradient ? 1 : 0) << " " << e.failed << " " << Hex(e.cpu_seconds);
  for (double v : e.u) os << " " << Hex(v);
  for (double v : e.p) os << " " << Hex(v);
  os << " " << Hex(e.cost);
  for (double v : e.gradient) os << " " << Hex(v);
  for (double v : e.constraints) os << " " << Hex(v);
  for (double v : e.constraint_gradients) os << " " << Hex(v);
  std::string f;
  for (const std::string& s : e.failures) f += (f.empty() ? "" : ",") + s;
  os << " " << (f.empty() ? "-" : f) << "\n";
  return os.str();
}

bool ParseJournalLine(const std::string& line, size_t P, size_t M, TuneEvaluation* e) {
  std::istringstream in(line);
  std::string tag;
  int wg = 0;
  if (!(in >> tag >> e->start >> wg >> e->failed) || tag != "E") return false;
  e->with_gradient = wg != 0;
  auto num = [&](double* v) {
    std::string w;
    if (!(in >> w)) return false;
    char* end = nullptr;
    *v = std::strtod(w.c_str(), &end);
    return end == w.c_str() + w.size();
  };
  auto nums = [&](std::vector<double>* v, size_t n) {
    v->resize(n);
    for (size_t i = 0; i < n; ++i)
      if (!num(&(*v)[i])) return false;
    return true;
  };
  if (!num(&e->cpu_seconds) || !nums(&e->u, P) || !nums(&e->p, P) || !num(&e->cost)) return false;
  if (e->with_gradient && !nums(&e->gradient, P)) return false;
  if (!nums(&e->constraints, M)) return false;
  if (e->with_gradient && !nums(&e->constraint_gradients, M * P)) return false;
  std::string f;
  if (!(in >> f)) return false;
  e->failures.clear();
  if (f != "-") {
    std::stringstream fs(f);
    std::string item;
    while (std::getline(fs, item, ',')) e->failures.push_back(item);
  }
  std::string extra;
  return !(in >> extra);
}

class Journal {
 public:
  Journal(const TuneOptions& o, const std::string& identity, size_t P, size_t M) : o_(o) {
    if (o.journal.empty()) return;
    const std::string header = "atc-tune-journal 1 " + identity;
    if (o.resume) {
      std::ifstream in(o.journal);
      if (!in) throw std::runtime_error("--resume: there is no journal '" + o.journal + "' of an interrupted tune");
      std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      std::istringstream lines(text);
      std::string line;
      if (!std::getline(lines, line) || line != header)
        throw std::runtime_error("--resume: the journal '" + o.journal + "' belongs to another tune (its configuration or [tune] section differ)");
      size_t at = header.size() + 1;
      valid_bytes_ = at;
      while (at < text.size()) {
        const size_t end = text.find('\n', at);
        if (end == std::string::npos) break;  // a torn last line (killed while writing it): dropped
        TuneEvaluation e;
        if (!ParseJournalLine(text.substr(at, end - at), P, M, &e))
          throw std::runtime_error("--resume: the journal '" + o.journal + "' is damaged");
        e.replayed = true;
        entries_.push_back(e);
        at = end + 1;
        valid_bytes_ = at;
      }
    }
    if (!o.write_journal) return;
    if (o.resume) {
      // Drop a torn last line, then append.
      if (::truncate(o.journal.c_str(), static_cast<off_t>(valid_bytes_)) != 0)
        throw std::runtime_error("cannot truncate the journal '" + o.journal + "'");
      file_ = std::fopen(o.journal.c_str(), "a");
    } else {
      file_ = std::fopen(o.journal.c_str(), "w");
      if (file_ != nullptr) std::fputs((header + "\n").c_str(), file_);
    }
    if (file_ == nullptr) throw std::runtime_error("cannot write the journal '" + o.journal + "'");
    std::fflush(file_);
  }
  ~Journal() {
    if (file_ != nullptr) std::fclose(file_);
  }
  /// The next replayed evaluation, if any is left; it must be at u with the same gradient flag.
  bool Next(const std::vector<double>& u, bool with_gradient, TuneEvaluation* e) {
    if (next_ >= entries_.size()) return false;
    const TuneEvaluation& j = entries_[next_];
    bool same = j.with_gradient == with_gradient && j.u.size() == u.size();
    for (size_t i = 0; same && i < u.size(); ++i) same = Bits(j.u[i]) == Bits(u[i]);
    if (!same)
      throw std::runtime_error("--resume: the journal '" + o_.journal + "' does not replay: evaluation " +
                               std::to_string(next_) + " was at another point");
    *e = j;
    ++next_;
    return true;
  }
  void Append(const TuneEvaluation& e) {
    if (file_ == nullptr) return;
    const std::string line = JournalLine(e);
    if (std::fputs(line.c_str(), file_) < 0 || std::fflush(file_) != 0 || ::fsync(fileno(file_)) != 0)
      throw std::runtime_error("writing the journal '" + o_.journal + "' failed");
  }

 private:
  const TuneOptions& o_;
  std::vector<TuneEvaluation> entries_;
  size_t next_ = 0, valid_bytes_ = 0;
  std::FILE* file_ = nullptr;
};

// ---- NLopt

nlopt_algorithm Algorithm(const std::string& name) {
  if (name == "slsqp") return NLOPT_LD_SLSQP;
  if (name == "ccsaq") return NLOPT_LD_CCSAQ;
  if (name == "mma") return NLOPT_LD_MMA;
  if (name == "lbfgs") return NLOPT_LD_LBFGS;
  if (name == "cobyla") return NLOPT_LN_COBYLA;
  if (name == "bobyqa") return NLOPT_LN_BOBYQA;
  throw ConfigError("tune.optimizer = '" + name + "': allowed: slsqp, ccsaq, mma, lbfgs, cobyla, bobyqa");
}

const char* ResultName(nlopt_result r) {
  switch (r) {
    case NLOPT_SUCCESS: return "success";
    case NLOPT_STOPVAL_REACHED: return "stopval_reached";
    case NLOPT_FTOL_REACHED: return "ftol_reached";
    case NLOPT_XTOL_REACHED: return "xtol_reached";
    case NLOPT_MAXEVAL_REACHED: return "maxeval_reached";
    case NLOPT_MAXTIME_REACHED: return "maxtime_reached";
    case NLOPT_FAILURE: return "failure";
    case NLOPT_INVALID_ARGS: return "invalid_args";
    case NLOPT_OUT_OF_MEMORY: return "out_of_memory";
    case NLOPT_ROUNDOFF_LIMITED: return "roundoff_limited";
    case NLOPT_FORCED_STOP: return "forced_stop";
    default: return "unknown";
  }
}

struct Driver {
  Engine* engine;
  Journal* journal;
  const TuneOptions* options;
  TuneResult* out;
  int start = 0;
  std::exception_ptr error;
  bool have_last = false;
  TuneEvaluation last;

  const TuneEvaluation& At(const double* x, size_t n, bool need_gradient) {
    std::vector<double> u(x, x + n);
    if (have_last && (last.with_gradient || !need_gradient)) {
      bool same = true;
      for (size_t i = 0; same && i < n; ++i) same = Bits(last.u[i]) == Bits(u[i]);
      if (same) return last;
    }
    TuneEvaluation e;
    if (!journal->Next(u, need_gradient, &e)) {
      e = engine->Evaluate(u, need_gradient, start);
      journal->Append(e);
    }
    e.start = start;
    out->history.push_back(e);
    (e.with_gradient ? out->with_gradient : out->value_only) += 1;
    (e.with_gradient ? out->gradient_cpu_seconds : out->value_cpu_seconds) += e.cpu_seconds;
    if (options->progress) options->progress(e);
    last = e;
    have_last = true;
    return last;
  }
};

double SafeObjective(unsigned n, const double* x, double* grad, void* data) {
  Driver& d = *static_cast<Driver*>(data);
  if (d.error) return HUGE_VAL;
  try {
    const TuneEvaluation& e = d.At(x, n, grad != nullptr);
    if (grad != nullptr)
      for (unsigned i = 0; i < n; ++i) grad[i] = e.gradient[i] * d.engine->DpDu(i, e.p[i]);
    return e.cost;
  } catch (...) {
    d.error = std::current_exception();
    return HUGE_VAL;
  }
}

void SafeConstraints(unsigned m, double* result, unsigned n, const double* x, double* grad, void* data) {
  Driver& d = *static_cast<Driver*>(data);
  if (d.error) {
    for (unsigned j = 0; j < m; ++j) result[j] = HUGE_VAL;
    return;
  }
  try {
    const TuneEvaluation& e = d.At(x, n, grad != nullptr);
    for (unsigned j = 0; j < m; ++j) result[j] = e.constraints[j];
    if (grad != nullptr)
      for (unsigned j = 0; j < m; ++j)
        for (unsigned i = 0; i < n; ++i) grad[j * n + i] = e.constraint_gradients[j * n + i] * d.engine->DpDu(i, e.p[i]);
  } catch (...) {
    d.error = std::current_exception();
    for (unsigned j = 0; j < m; ++j) result[j] = HUGE_VAL;
  }
}

double Violation(const TuneEvaluation& e) {
  double v = 0.0;
  for (double g : e.constraints) v = std::max(v, g);
  return v;
}

}  // namespace

std::string TuneIdentity(const Config& base, const TuneSettings& s) {
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(Fnv(ToIni(base) + "\n[tune]\n" + s.text)));
  return buf;
}

Config TunedConfig(const Config& base, const TuneSettings& s, const std::vector<double>& values) {
  Config c = base;
  for (size_t i = 0; i < s.parameters.size(); ++i) SetParameter(c, s.parameters[i], values[i]);
  c.sweep.seed = s.holdout_seed;
  c.sweep.runs = std::max<long>(s.holdout, 1);
  return c;
}

TuneResult Tune(const Config& base, const TuneSettings& s, const TuneOptions& options) {
  Engine engine(base, s, options);
  engine.PrepareReference();
  engine.PrepareTraining();
  TuneResult out;
  out.reference = engine.reference();
  out.reference.push_back(engine.effort0());
  out.sensitivity_cost_ratio = engine.cost_ratio();
  const size_t P = s.parameters.size(), M = engine.constraint_names().size();
  Journal journal(options, TuneIdentity(base, s), P, M);
  std::vector<double> lo, hi;
  engine.Bounds(&lo, &hi);
  const nlopt_algorithm alg = Algorithm(s.optimizer);
  std::vector<std::string> statuses;
  for (int start = 0; start < s.starts; ++start) {
    std::vector<double> u(P, 0.0);
    if (start > 0)
      for (size_t i = 0; i < P; ++i) {
        const uint64_t r = SplitMix(SplitMix(s.start_seed) ^ SplitMix(static_cast<uint64_t>(start) * 1000003ULL + i));
        const double x = static_cast<double>(r >> 11) * 0x1.0p-53;
        u[i] = lo[i] + x * (hi[i] - lo[i]);
      }
    Driver d{&engine, &journal, &options, &out, start, nullptr, false, {}};
    nlopt_opt opt = nlopt_create(alg, static_cast<unsigned>(P));
    if (opt == nullptr) throw std::runtime_error("NLopt could not create the optimizer");
    nlopt_set_lower_bounds(opt, lo.data());
    nlopt_set_upper_bounds(opt, hi.data());
    nlopt_set_min_objective(opt, SafeObjective, &d);
    if (M > 0) {
      const std::vector<double> tol(M, kFeasibleTol);
      nlopt_add_inequality_mconstraint(opt, static_cast<unsigned>(M), SafeConstraints, &d, tol.data());
    }
    nlopt_set_maxeval(opt, static_cast<int>(s.max_evals));
    nlopt_set_xtol_rel(opt, s.xtol_rel);
    nlopt_set_ftol_rel(opt, s.ftol_rel);
    double f = 0.0;
    const nlopt_result r = nlopt_optimize(opt, u.data(), &f);
    nlopt_destroy(opt);
    if (d.error) std::rethrow_exception(d.error);
    statuses.push_back(ResultName(r));
  }
  // The result: the feasible evaluation of least cost over every start (ties: the earliest);
  // without a feasible one, the least violation.
  int best = -1;
  for (size_t k = 0; k < out.history.size(); ++k) {
    const TuneEvaluation& e = out.history[k];
    if (!std::isfinite(e.cost)) continue;
    if (best < 0) {
      best = static_cast<int>(k);
      continue;
    }
    const TuneEvaluation& b = out.history[static_cast<size_t>(best)];
    const bool ef = Violation(e) <= kFeasibleTol, bf = Violation(b) <= kFeasibleTol;
    if ((ef && !bf) || (ef == bf && (ef ? e.cost < b.cost : Violation(e) < Violation(b)))) best = static_cast<int>(k);
  }
  if (best < 0) throw std::runtime_error("tune: no evaluation gave a finite cost");
  const TuneEvaluation& b = out.history[static_cast<size_t>(best)];
  out.result_evaluation = best;
  out.result_values = b.p;
  out.result_train_cost = b.cost;
  out.nlopt_status = statuses[static_cast<size_t>(b.start)];
  out.start_values = engine.p0();
  out.start_train_cost = out.history.front().cost;
  for (const TuneEvaluation& e : out.history)
    if (e.start == 0) {
      out.start_train_cost = e.cost;  // the first evaluation of start 0 is at the start
      break;
    }
  // The certificate's margin at the start and the result.
  for (int which = 0; which < 2; ++which) {
    Config c = TunedConfig(base, s, which == 0 ? out.start_values : out.result_values);
    c.sweep = SweepConfig{};
    c.allow_unstable_gains = true;
    Validate(c);
    const auto model = MakeModel(c);
    (which == 0 ? out.lambda_min_start : out.lambda_min_result) = model->certificate().margin_coefficient;
    (which == 0 ? out.gain_condition_start : out.gain_condition_result) = model->certificate().gain_condition_holds;
  }
  if (s.holdout > 0) engine.Holdout(out.start_values, out.result_values, &out);
  return out;
}

}  // namespace atc::experiment
