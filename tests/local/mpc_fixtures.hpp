#pragma once
/// @file mpc_fixtures.hpp
/// @brief The FL-MPC problem on the default machine and random states and inputs inside the
///        strokes, shared by the tests of mpc_problem.hpp.

#include "excaplan/local/mpc_problem.hpp"
#include "support/model_fixtures.hpp"

#include <random>

namespace excaplan::test {

using excaplan::local::FlMpcProblem;

using Vx = FlMpcProblem::Vx;
using Vu = FlMpcProblem::Vu;
using Vc = FlMpcProblem::Vc;

inline FlMpcProblem make_problem(int n = 50) {
  const excaplan::Model& m = default_model();
  return FlMpcProblem(m.cylinder_dynamics(), m.limits(), n, 0.02);
}

inline Vx random_state(std::mt19937& rng, double margin = 0.02) {
  const excaplan::Limits& lim = default_model().limits();
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  Vx x;
  x(0) = -1.0 + 2.0 * u01(rng);
  for (int j = 1; j < 4; ++j)
    x(j) = lim.q_L_min()(j) + margin + (lim.q_L_max()(j) - lim.q_L_min()(j) - 2 * margin) * u01(rng);
  for (int j = 0; j < 4; ++j) x(4 + j) = 0.6 * u01(rng) - 0.3;
  return x;
}

inline Vu random_input(std::mt19937& rng) {
  std::normal_distribution<double> g(0.0, 1.0);
  return Vu(g(rng), g(rng), g(rng), g(rng));
}

}  // namespace excaplan::test
