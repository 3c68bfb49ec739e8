#pragma once
/// @file
/// Layer 5 (Lyapunov): closed_loop::Model for the closed loop of any law (control/declarations.h):
/// the declarations turned into the run-time description, and the evaluations forwarded to the
/// compile-time loop. Instantiated once per registered law and variant, in the law's registry
/// file (experiment/registered_laws.h).

#include <cmath>
#include <limits>
#include <utility>

#include <Eigen/Core>

#include "atc/closed_loop/closed_loop.h"
#include "atc/closed_loop/model.h"
#include "atc/control/registration.h"
#include "atc/lyapunov/lyapunov.h"

namespace atc::lyapunov {

/// What a loop needs besides its parts: the initial state and the stop thresholds.
struct LoopSetup {
  Eigen::Vector2d q0{0.0, 0.0}, qd0{0.0, 0.0};
  control::InitialEstimates estimates;
  double det_threshold = 1e-3;  ///< stop when |det| < det_threshold |det J(q(0), theta_k)|
  double qdot_max = 1e3;        ///< stop as diverged when |q'| > qdot_max
};

/// The state every model of a loop `Loop` of Law holds, and the bodies of its hot evaluations
/// (f, its Jacobian, the root functions), which HotEvaluations turns into the overrides.
template <class Law, class Loop> class LoopHolder : public closed_loop::Model {
 public:
  using State = typename Loop::template State<double>;
  static constexpr int kSize = Loop::kSize;
  static constexpr int kIntegrated = Loop::kIntegrated;

  const Loop& loop() const { return loop_; }

 protected:
  LoopHolder(const Loop& loop, const LoopSetup& setup) : loop_(loop), setup_(setup) {}

  bool Rhs(double t, const double* z, double* zdot) const {
    Eigen::Map<State> fm(zdot);
    loop_.CalcDerivatives(t, Eigen::Map<const State>(z), fm);
    return fm.template head<kIntegrated>().allFinite();
  }
  bool Jacobian(double t, const double* z, double* J) const {
    Eigen::Map<Eigen::Matrix<double, kIntegrated, kIntegrated>> out(J);
    out = loop_.Jacobian(t, Eigen::Map<const State>(z));
    return out.allFinite();
  }
  void Stops(const double* z, double* g) const {
    Eigen::Map<const State> zm(z);
    const model::JointTrig<double> tr = model::JointTrig<double>::From(zm.template segment<2>(closed_loop::kQ));
    loop_.law().Stops(tr, zm.template segment<Law::kStates>(closed_loop::kPlantStates), det_floor_sq_, g);
    g[Law::kStops.size()] = qdot_max_sq_ - zm.template segment<2>(closed_loop::kQdot).squaredNorm();
  }

  Loop loop_;
  LoopSetup setup_;
  double det0_ = 0.0, det_floor_sq_ = 0.0, qdot_max_sq_ = 0.0;
};

/// The hot evaluations as overrides: flattened (ATC_FLATTEN, every call inlined) for a
/// production law, with the compiler's own inlining for a testing mutation (Law::kTesting),
/// whose loops compile in translation units of their own (experiment/registered_laws.h): the
/// flattening is what makes a law's unit slow to compile, and a mutant's speed does not matter.
template <class Law, class Loop, bool kFlatten = !Law::kTesting> class HotEvaluations;
template <class Law, class Loop> class HotEvaluations<Law, Loop, true> : public LoopHolder<Law, Loop> {
 public:
  ATC_FLATTEN bool CalcRhs(double t, const double* z, double* zdot) const override { return this->Rhs(t, z, zdot); }
  ATC_FLATTEN bool CalcJacobian(double t, const double* z, double* J) const override { return this->Jacobian(t, z, J); }
  ATC_FLATTEN void CalcStops(double, const double* z, double* g) const override { this->Stops(z, g); }

 protected:
  using LoopHolder<Law, Loop>::LoopHolder;
};
template <class Law, class Loop> class HotEvaluations<Law, Loop, false> : public LoopHolder<Law, Loop> {
 public:
  bool CalcRhs(double t, const double* z, double* zdot) const override { return this->Rhs(t, z, zdot); }
  bool CalcJacobian(double t, const double* z, double* J) const override { return this->Jacobian(t, z, J); }
  void CalcStops(double, const double* z, double* g) const override { this->Stops(z, g); }

 protected:
  using LoopHolder<Law, Loop>::LoopHolder;
};

/// What the models of Law's loops share (LoopModel here, EffectsLoopModel in effects_model.h):
/// the declarations made from Law's and the plant's, the stops, and the evaluations of V' that
/// only forward to the compile-time loop `Loop` (ClosedLoop<Law> or EffectsLoop<Law>).
template <class Law, class Loop> class LawModel : public HotEvaluations<Law, Loop> {
  using Base = HotEvaluations<Law, Loop>;

 public:
  using State = typename Loop::template State<double>;
  static constexpr int kSize = Loop::kSize;
  static constexpr int kIntegrated = Loop::kIntegrated;

  double CalcLyapunovRate(double t, const double* z, const double* f) const override {
    return Rate(t, Eigen::Map<const State>(z), Eigen::Map<const State>(f));
  }
  void CalcLyapunovGradient(double t, const double* z, double* g) const override {
    Eigen::Map<Eigen::Matrix<double, kSize + 1, 1>> out(g);
    out = LyapunovGradient(loop_, t, State(Eigen::Map<const State>(z)));
  }
  double CalcLyapunovDirectional(double t, const double* z, const double* dz) const override {
    return LyapunovDirectional(loop_, t, State(Eigen::Map<const State>(z)), State(Eigen::Map<const State>(dz)));
  }

 protected:
  using Base::loop_;
  using Base::setup_;
  using Base::det0_;
  using Base::det_floor_sq_;
  using Base::qdot_max_sq_;

  /// The declarations: the plant's blocks, Law's, then `held` (discrete blocks); the loop's
  /// channels, Law's, then `channels`; Law's stops and "diverged"; Law's figures, then `figures`.
  template <class Held, class Channels, class Figures>
  LawModel(const Loop& loop, const LoopSetup& setup, const Held& held, const Channels& channels, const Figures& figures)
      : Base(loop, setup) {
    this->type_ = Law::kType;
    this->size_ = kSize;
    auto add = [](std::vector<closed_loop::Slice>& out, const auto& specs, int& at, bool discrete) {
      for (const auto& s : specs) {
        closed_loop::Slice sl{s.name, at, s.size, s.unit, 1.0, discrete};
        if constexpr (std::is_same_v<std::decay_t<decltype(s)>, control::BlockSpec>) sl.scale = s.scale;
        out.push_back(sl);
        at += s.size;
      }
    };
    int offset = 0;
    add(this->blocks_, closed_loop::kPlantBlocks, offset, false);
    add(this->blocks_, Law::kBlocks, offset, false);
    this->integrated_size_ = offset;
    add(this->blocks_, held, offset, true);
    int coffset = 0;
    add(this->channels_, closed_loop::kLoopChannels, coffset, false);
    add(this->channels_, Law::kChannels, coffset, false);
    add(this->channels_, channels, coffset, false);
    this->channel_size_ = coffset;
    for (const control::StopSpec& s : Law::kStops) this->stops_.push_back({s.status, s.message});
    this->stops_.push_back({"diverged", "|q'| exceeded solver.qdot_max"});
    for (const char* f : Law::kFigures) this->figures_.push_back(f);
    for (const char* f : figures) this->figures_.push_back(f);
    const auto& td = loop_.arm().theta_d();
    const auto& tk = loop_.camera().theta_k();
    this->parameters_.push_back({"theta_d", std::vector<double>(td.data(), td.data() + td.size())});
    this->parameters_.push_back({"theta_k", std::vector<double>(tk.data(), tk.data() + tk.size())});
    this->certificate_.dissipation = Law::kDissipation;
    this->certificate_.gain_condition = Law::kGainCondition;
    this->certificate_.gain_condition_holds = loop_.law().SatisfiesGainCondition();
    this->certificate_.margin_coefficient = loop_.law().MarginCoefficient();
    this->observer_ = kObserverAt;
    det0_ = std::fabs(camera::JacobianDeterminant<double>(setup.q0, tk));
    det_floor_sq_ = std::pow(setup.det_threshold * det0_, 2);
    qdot_max_sq_ = setup.qdot_max * setup.qdot_max;
  }
  template <class Z, class F> double Rate(double t, const Z& zm, const F& fm) const {
    return fm.allFinite() ? LyapunovRateAlong(loop_, t, State(zm), State(fm)) : std::numeric_limits<double>::quiet_NaN();
  }

  /// The offset of Law's observer x^ in the state (its declared kObserverBlock), -1 if none.
  static constexpr int kObserverAt =
      control::ObserverOffset<Law>() < 0 ? -1 : closed_loop::kPlantStates + control::ObserverOffset<Law>();
};

inline constexpr std::array<control::BlockSpec, 0> kNoBlocks{};
inline constexpr std::array<control::ChannelSpec, 0> kNoChannels{};
inline constexpr std::array<const char*, 0> kNoFigures{};

template <class Law> class LoopModel final : public LawModel<Law, closed_loop::ClosedLoop<Law>> {
  using Base = LawModel<Law, closed_loop::ClosedLoop<Law>>;
  using Base::loop_;
  using Base::setup_;
  using Base::det0_;
  using Base::Rate;

 public:
  using Loop = closed_loop::ClosedLoop<Law>;
  using State = typename Base::State;
  static constexpr int kSize = Loop::kSize;

  LoopModel(const Loop& loop, const LoopSetup& setup) : Base(loop, setup, kNoBlocks, kNoChannels, kNoFigures) {}

  void InitialState(double* z0) const override {
    Eigen::Map<State> out(z0);
    out = loop_.InitialState(setup_.q0, setup_.qd0, setup_.estimates);
  }
  void CalcChannels(double t, const double* z, double* out) const override {
    Eigen::Map<const State> zm(z);
    WriteChannels(loop_.CalcControl(t, zm), zm, out);
  }
  void CalcFigures(const control::SampleLogView& log, double* out) const override {
    namespace ch = closed_loop::channel;
    const control::FigureContext ctx{loop_.arm().theta_d(), loop_.camera().theta_k(), det0_, closed_loop::kPlantStates,
                                     ch::kLoopSize, ch::kXd, ch::kXdDot, ch::kX};
    loop_.law().Figures(log, ctx, out);
  }
  closed_loop::CertificateSample Certify(double t, const double* z, double* f) const override {
    Eigen::Map<const State> zm(z);
    Eigen::Map<State> fm(f);
    closed_loop::CertificateSample s = CertifyTerms(loop_.CalcDerivatives(t, zm, fm), zm);
    s.rate = Rate(t, zm, fm);
    return s;
  }
  closed_loop::CertificateSample CalcChannelsCertified(double t, const double* z, double* out, double* f) const override {
    Eigen::Map<const State> zm(z);
    Eigen::Map<State> fm(f);
    const typename Loop::template Terms<double> c = loop_.CalcDerivatives(t, zm, fm);  // CalcControl's terms
    WriteChannels(c, zm, out);
    closed_loop::CertificateSample s = CertifyTerms(c, zm);
    s.rate = std::numeric_limits<double>::quiet_NaN();
    return s;
  }

 private:
  template <class Z> void WriteChannels(const typename Loop::template Terms<double>& c, const Z& zm, double* out) const {
    namespace ch = closed_loop::channel;
    const Eigen::Vector2d qd = zm.template segment<2>(closed_loop::kQdot);
    const Eigen::Vector2d xdot = camera::ImageJacobian(c.trig, loop_.camera().theta_k()) * qd;
    for (int i = 0; i < 2; ++i) {
      out[ch::kX + i] = c.x(i);
      out[ch::kXd + i] = c.desired.x(i);
      out[ch::kXdot + i] = xdot(i);
      out[ch::kXdDot + i] = c.desired.xdot(i);
      out[ch::kTau + i] = c.tau(i);
    }
    out[ch::kV] = loop_.LyapunovValue(c, zm);
    out[ch::kVRateClaimed] = loop_.ClaimedRate(c, zm);
    loop_.law().Channels(c, out + ch::kLoopSize);
  }
  template <class Z> closed_loop::CertificateSample CertifyTerms(const typename Loop::template Terms<double>& c, const Z& zm) const {
    closed_loop::CertificateSample s;
    s.V = loop_.LyapunovValue(c, zm);
    s.dissipation = loop_.law().Dissipation(c);
    s.defect = loop_.Defect(c, zm);
    s.margin_norm2 = loop_.law().MarginNorm2(c);
    return s;
  }
};

}  // namespace atc::lyapunov
