// The registry is made from the laws' own declarations (control/registration.h,
// experiment/registered_laws.h): every entry says what its law's header declares, every declared
// mutation makes a loop of its own, every declared gain key reaches the law's gains, and
// controller.gamma_g with its legacy spelling (entries 4-5 of controller.gamma_d) for
// transpose_jacobian_adaptive.
#include <cmath>
#include <set>
#include <string>
#include <tuple>
#include <vector>

#include <gtest/gtest.h>

#include "../test_support.h"
#include "atc/experiment/law_list.h"
#include "atc/experiment/registry.h"
#include "atc/experiment/simulation.h"
#include "atc/experiment/sweep.h"

namespace atc::experiment {
namespace {

template <class... Law, class F> void ForEachLaw(LawList<Law...>, F&& f) { (f(static_cast<Law*>(nullptr)), ...); }

/// A configuration the law accepts (a set-point law gets a set point).
Config Accepted(const std::string& type) { return atc::testing::LoopVariants(type).at(0).config; }

TEST(RegistryTest, EveryEntryIsItsLawsDeclarations) {
  size_t i = 0;
  ForEachLaw(RegisteredLawList{}, [&](auto* tag) {
    using Law = std::remove_pointer_t<decltype(tag)>;
    ASSERT_LT(i, Registry().size());
    const ControllerType& t = Registry()[i++];
    EXPECT_EQ(t.name, Law::kType);
    EXPECT_EQ(t.summary, Law::kSummary);
    EXPECT_EQ(t.ignores, Law::kIgnores);
    EXPECT_EQ(t.needs_image_velocity, Law::kNeedsImageVelocity);
    EXPECT_EQ(t.observer, Law::kObserverBlock != nullptr) << t.name;
    ASSERT_EQ(t.mutations.size(), Law::kMutations.size()) << t.name;
    for (size_t m = 0; m < t.mutations.size(); ++m) EXPECT_EQ(t.mutations[m], Law::kMutations[m].name);
    std::vector<std::string> keys;
    std::apply([&](const auto&... k) { (keys.push_back(k.key), ...); }, Law::kGainKeys);
    if constexpr (control::HasProjected<Law>::value) {
      keys.insert(keys.end(), ProjectionKeys().begin(), ProjectionKeys().end());
      ASSERT_EQ(t.projection_mutations.size(), Law::Projected::kProjectionMutations.size());
      for (size_t m = 0; m < t.projection_mutations.size(); ++m)
        EXPECT_EQ(t.projection_mutations[m], Law::Projected::kProjectionMutations[m].name);
    } else {
      EXPECT_TRUE(t.projection_mutations.empty()) << t.name;
    }
    EXPECT_EQ(t.keys, keys);
  });
  EXPECT_EQ(i, Registry().size());
  EXPECT_EQ(Registry().front().name, "yih_wu_2020") << "the default law comes first";
}

/// The model a law's observer block names (x^) is where the model says it is, and only a law
/// that declares one has it.
TEST(RegistryTest, TheObserverBlockIsTheLawsDeclaredOne) {
  for (const ControllerType& t : Registry()) {
    const std::unique_ptr<closed_loop::Model> m = MakeModel(Accepted(t.name));
    if (!t.observer) {
      EXPECT_EQ(m->observer_offset(), -1) << t.name;
      continue;
    }
    const closed_loop::Slice* b = m->block("x_hat");
    ASSERT_NE(b, nullptr) << t.name;
    EXPECT_EQ(m->observer_offset(), b->offset) << t.name;
  }
}

/// Every declared mutation is a loop of its own: its f differs from the production law's and from
/// every other mutation's at random states (a name folded onto the wrong instantiation, or onto
/// none, would not).
TEST(RegistryTest, EveryDeclaredMutationMakesItsOwnLoop) {
  for (const ControllerType& t : Registry()) {
    std::vector<std::pair<std::string, Config>> cases;
    std::vector<std::vector<Eigen::VectorXd>> rates;  // f of each case at the same states
    for (const std::string& m : t.mutations) {
      Config c = Accepted(t.name);
      c.controller.mutation = m;
      cases.emplace_back(m, c);
    }
    for (const std::string& m : t.projection_mutations) {
      Config c = Accepted(t.name);
      c.controller.projection = "box";
      c.controller.mutation = m;
      cases.emplace_back(m + " (box)", c);
    }
    for (const auto& [name, mutant] : cases) {
      Validate(mutant);
      Config production = mutant;
      production.controller.mutation = "none";
      const std::unique_ptr<closed_loop::Model> a = MakeModel(production), b = MakeModel(mutant);
      ASSERT_EQ(a->size(), b->size());
      atc::testing::StateSampler sampler(production);
      double differs = 0.0;
      Eigen::VectorXd fa(a->size()), fb(b->size());
      rates.emplace_back();
      for (int n = 0; n < 50; ++n) {
        const Eigen::VectorXd z = sampler.Draw();
        const double time = sampler.DrawTime();
        a->CalcRhs(time, z.data(), fa.data());
        b->CalcRhs(time, z.data(), fb.data());
        differs = std::max(differs, (fa - fb).norm() / (1.0 + fa.norm()));
        rates.back().push_back(fb);
      }
      EXPECT_GT(differs, 1e-6) << t.name << " with " << name << " is the production law";
    }
    for (size_t i = 0; i < cases.size(); ++i)
      for (size_t j = i + 1; j < cases.size(); ++j) {
        if (cases[i].second.controller.projection != cases[j].second.controller.projection) continue;  // other states
        double differs = 0.0;
        for (size_t n = 0; n < rates[i].size(); ++n)
          differs = std::max(differs, (rates[i][n] - rates[j][n]).norm() / (1.0 + rates[i][n].norm()));
        EXPECT_GT(differs, 1e-6) << t.name << ": " << cases[i].first << " and " << cases[j].first << " are one loop";
      }
    Config unknown = Accepted(t.name);
    unknown.controller.mutation = "no_such_mutation";
    EXPECT_THROW(MakeModel(unknown), ConfigError) << t.name;
  }
}

/// Each declared gain key reaches its member of the law's gains: set in the configuration, read
/// back from the law of the made loop.
TEST(RegistryTest, EveryDeclaredGainKeyReachesTheLawsGains) {
  ForEachLaw(RegisteredLawList{}, [&](auto* tag) {
    using Law = std::remove_pointer_t<decltype(tag)>;
    auto check = [&](const auto& k) {
      Config c = Accepted(Law::kType);
      const ControllerValues v = ControllerKeyValues(c.controller, k.key);
      if (v.size == 0) return;  // an optional key, not given (controller.gamma_g): its own test below
      if (k.legacy_of != nullptr && ControllerKeyValues(c.controller, k.legacy_of).size > 0) return;
      double* values = const_cast<double*>(v.data);
      for (int i = 0; i < v.size; ++i) values[i] = 0.25 + 0.125 * i;
      const typename Law::Gains g = MakeGains<Law>(c);
      using Member = std::decay_t<decltype(g.*(k.member))>;
      const double* got = control::GainData(const_cast<Member&>(g.*(k.member)));
      for (int i = 0; i < control::GainSize<Member>(); ++i)
        EXPECT_EQ(got[i], 0.25 + 0.125 * (k.first + i)) << Law::kType << ": controller." << k.key << " entry " << i;
    };
    std::apply([&](const auto&... k) { (check(k), ...); }, Law::kGainKeys);
  });
}

// ---- controller.gamma_g and its legacy spelling -----------------------------------------------

Config Transpose() {
  Config c;
  c.controller.type = "transpose_jacobian_adaptive";
  c.trajectory.type = "setpoint";
  c.solver.t_final = 0.5;
  return c;
}

Config FromIni(const std::string& text) {
  Config c;
  ApplyIni(c, text, "test.ini");
  return c;
}

TEST(GammaG, TheLegacySpellingIsReadWhenGammaGIsNotGiven) {
  const Config legacy = FromIni(
      "[controller]\ntype = transpose_jacobian_adaptive\ngamma_d = 1 1 1 0.3 0.7\n[trajectory]\ntype = setpoint\n");
  Validate(legacy);
  const control::TransposeJacobianGains g = MakeGains<control::TransposeJacobianAdaptive>(legacy);
  EXPECT_EQ(g.gamma_g, Eigen::Vector2d(0.3, 0.7));
  // Written as it was read: gamma_d, and no gamma_g line, so the text (and its hash) is what
  // atc wrote before controller.gamma_g existed.
  const std::string ini = ToIni(legacy);
  EXPECT_NE(ini.find("gamma_d = 1 1 1 0.3 0.7\n"), std::string::npos) << ini;
  EXPECT_EQ(ini.find("gamma_g"), std::string::npos) << ini;
  EXPECT_EQ(ToIni(FromIni(ini)), ini);
  // The same for the defaults, which give gamma_d without anyone writing it.
  const std::string defaults = ToIni(Transpose());
  EXPECT_NE(defaults.find("gamma_d = 0.5 0.5 0.5 0.5 0.5\n"), std::string::npos) << defaults;
  EXPECT_EQ(defaults.find("gamma_g"), std::string::npos) << defaults;
  // Another law never writes gamma_g.
  EXPECT_EQ(ToIni(Config{}).find("gamma_g"), std::string::npos);
}

TEST(GammaG, GivenItIsReadWrittenAloneAndRunsAsTheLegacySpelling) {
  const Config spelled = FromIni(
      "[controller]\ntype = transpose_jacobian_adaptive\ngamma_g = 0.3 0.7\n[trajectory]\ntype = setpoint\n"
      "[solver]\nt_final = 0.5\n");
  Validate(spelled);
  EXPECT_EQ(MakeGains<control::TransposeJacobianAdaptive>(spelled).gamma_g, Eigen::Vector2d(0.3, 0.7));
  const std::string ini = ToIni(spelled);
  EXPECT_NE(ini.find("gamma_g = 0.3 0.7\n"), std::string::npos) << ini;
  EXPECT_EQ(ini.find("gamma_d"), std::string::npos) << "the legacy key is not written beside gamma_g: " << ini;
  const Config replayed = FromIni(ini);
  Validate(replayed);  // not refused as both given
  EXPECT_EQ(ToIni(replayed), ini);
  // One value means that value times I2.
  EXPECT_EQ(MakeGains<control::TransposeJacobianAdaptive>(FromIni(
                "[controller]\ntype = transpose_jacobian_adaptive\ngamma_g = 0.4\n[trajectory]\ntype = setpoint\n"))
                .gamma_g,
            Eigen::Vector2d(0.4, 0.4));

  // The run is the legacy spelling's, bit for bit.
  Config legacy = Transpose();
  legacy.controller.gamma_d << 1, 1, 1, 0.3, 0.7;
  legacy.explicit_keys.insert("controller.gamma_d");
  Validate(legacy);
  Simulator sim;
  RunResult a, b;
  sim.Run(legacy, a);
  sim.Run(spelled, b);
  ASSERT_EQ(a.summary.status, "ok");
  EXPECT_EQ(a.log.states, b.log.states);
  EXPECT_EQ(a.summary.figures, b.summary.figures);
  // And gamma_g is read: another value gives another run.
  Config other = spelled;
  other.controller.gamma_g = {0.6, 0.7};
  RunResult c;
  sim.Run(other, c);
  EXPECT_NE(a.log.states, c.log.states);
}

TEST(GammaG, BothSpellingsGivenAreRefusedNamingBoth) {
  const std::string both =
      "[controller]\ntype = transpose_jacobian_adaptive\ngamma_d = 1 1 1 0.3 0.7\ngamma_g = 0.3 0.7\n"
      "[trajectory]\ntype = setpoint\n";
  try {
    Validate(FromIni(both));
    ADD_FAILURE() << "accepted";
  } catch (const ConfigError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("controller.gamma_g"), std::string::npos) << what;
    EXPECT_NE(what.find("controller.gamma_d"), std::string::npos) << what;
  }
  // A sweep of the legacy key with gamma_g given, too.
  Config swept = FromIni("[controller]\ntype = transpose_jacobian_adaptive\ngamma_g = 0.5\n[trajectory]\ntype = setpoint\n"
                         "[sweep]\nruns = 2\ncontroller.gamma_d = factor uniform 0.5 2\n");
  EXPECT_THROW(Validate(swept), ConfigError);
  // A sweep of gamma_g needs gamma_g given; given, its draws reach the law.
  EXPECT_THROW(Validate(FromIni("[controller]\ntype = transpose_jacobian_adaptive\n[trajectory]\ntype = setpoint\n"
                                "[sweep]\nruns = 2\ncontroller.gamma_g = uniform 0.1 1\n")),
               ConfigError);
  const Config base = FromIni("[controller]\ntype = transpose_jacobian_adaptive\ngamma_g = 0.5\n[trajectory]\ntype = setpoint\n"
                              "[sweep]\nruns = 2\ncontroller.gamma_g = uniform 0.1 1\n");
  Validate(base);
  const Config run1 = DrawRun(base, 1, nullptr);
  const control::TransposeJacobianGains g = MakeGains<control::TransposeJacobianAdaptive>(run1);
  EXPECT_EQ(g.gamma_g(0), run1.controller.gamma_g[0]);
  EXPECT_NE(g.gamma_g(0), 0.5);
  EXPECT_GT(g.gamma_g(0), 0.1);
  EXPECT_LT(g.gamma_g(1), 1.0);
}

}  // namespace
}  // namespace atc::experiment
