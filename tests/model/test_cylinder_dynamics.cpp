// Cylinder-space dynamics (eq. 3) against the joint-space route, finite differences and forward
// AD. Its own translation unit: its two AD evaluations make it the heaviest test of the model.
#include "support/finite_diff.hpp"
#include "support/linear_algebra.hpp"
#include "support/model_fixtures.hpp"

#include <catch2/catch.hpp>
#include <unsupported/Eigen/AutoDiff>

using namespace excaplan;

// Every test case runs on the default machine and on the lateral-COM one (ON_BOTH_MACHINES,
// model_fixtures.hpp), so that the lateral terms reach the cylinder-space dynamics and their AD
// and analytic derivatives too.
using excaplan::test::machine;
using AD12 = Eigen::AutoDiffScalar<Eigen::Matrix<double, 12, 1>>;  // x = [q_L; qdot_L], then v

TEST_CASE("M_L = J_L^T M_theta J_L is symmetric positive definite", "[cylinder_dynamics]") {
  ON_BOTH_MACHINES();
  const CylinderDynamics& cd = machine().cylinder_dynamics();
  std::mt19937 rng(41);
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(300, 41)) {
    const auto t = cd.terms(L, test::random_velocity(rng, 0.3), 900.0);
    CHECK((t.M_L - t.M_L.transpose()).cwiseAbs().maxCoeff() < 1e-9 * t.M_L.norm());
    CHECK(test::min_symmetric_eigenvalue(t.M_L) > 0.0);
    const Eigen::Matrix4d JL = machine().linkage().jacobian_L(L);
    CHECK((t.M_L - JL.transpose() * machine().joint_dynamics().mass_matrix(t.q_theta, 900.0) * JL).norm() <
          1e-9 * t.M_L.norm());
  }
}

TEST_CASE("cylinder-space and joint-space dynamics predict the same motion", "[cylinder_dynamics]") {
  ON_BOTH_MACHINES();
  const Model& m = machine();
  const CylinderDynamics& cd = m.cylinder_dynamics();
  std::mt19937 rng(42);
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(200, 42, 1e-3)) {
    const Eigen::Vector4d Ld = test::random_velocity(rng, 0.3);
    const Eigen::Vector4d u(2e4, 3e5, -1e5, 5e4), delta_L(1e3, -2e4, 1e4, 3e3);
    const Eigen::Vector4d Ldd = cd.forward_dynamics(L, Ld, Eigen::Vector4d(u + delta_L), 400.0);
    // Joint space: qddot = M^-1(-h + J_theta^T u + Delta) with Delta = J_L^-T Delta_L = J_theta^T Delta_L.
    const Eigen::Vector4d q = m.joint_angles(L);
    const Eigen::Matrix4d JL = m.linkage().jacobian_L(L), Jt = m.linkage().jacobian_theta(q);
    const Eigen::Vector4d qd = JL * Ld;
    const Eigen::Vector4d qdd = m.joint_dynamics().forward_dynamics(q, qd, Eigen::Vector4d(Jt.transpose() * (u + delta_L)), 400.0);
    // qddot_theta = J_L qddot_L + Jdot_L qdot_L.
    const Eigen::Vector4d mapped = JL * Ldd + m.linkage().velocity_product(L, Ld);
    CHECK((mapped - qdd).cwiseAbs().maxCoeff() < 1e-7 * (1.0 + qdd.cwiseAbs().maxCoeff()));
    // Inverse dynamics in cylinder space returns the forces.
    CHECK((cd.inverse_dynamics(L, Ld, Ldd, 400.0) - (u + delta_L)).cwiseAbs().maxCoeff() < 1e-4);
  }
}

TEST_CASE("h_L equals the cylinder forces needed for zero cylinder acceleration", "[cylinder_dynamics]") {
  ON_BOTH_MACHINES();
  const CylinderDynamics& cd = machine().cylinder_dynamics();
  std::mt19937 rng(43);
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(100, 43)) {
    const Eigen::Vector4d Ld = test::random_velocity(rng, 0.3), Ldd = test::random_velocity(rng, 1.0);
    const auto t = cd.terms(L, Ld);
    CHECK((cd.inverse_dynamics(L, Ld, Eigen::Vector4d::Zero()) - t.h_L).cwiseAbs().maxCoeff() < 1e-6);
    CHECK((cd.inverse_dynamics(L, Ld, Ldd) - (t.M_L * Ldd + t.h_L)).cwiseAbs().maxCoeff() < 1e-6);
  }
}

TEST_CASE("AD derivatives of M_L and h_L w.r.t. x = [q_L; qdot_L] match finite differences", "[cylinder_dynamics][autodiff]") {
  ON_BOTH_MACHINES();
  using AD = AD12;  // one AD type for the file: each costs seconds of compile time
  const CylinderDynamics& cd = machine().cylinder_dynamics();
  std::mt19937 rng(44);
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(20, 44, 1e-2)) {
    const Eigen::Vector4d Ld = test::random_velocity(rng, 0.3);
    Vector4<AD> La, Lda;
    for (int i = 0; i < 4; ++i) {
      La(i) = AD(L(i), 12, i);
      Lda(i) = AD(Ld(i), 12, 4 + i);
    }
    const auto t = cd.terms(La, Lda, 500.0);
    Eigen::Matrix<double, 8, 1> x;
    x << L, Ld;
    const Eigen::MatrixXd fd = test::jacobian(
        [&](const Eigen::Matrix<double, 8, 1>& s) { return cd.terms(s.head<4>(), s.tail<4>(), 500.0).h_L; }, x);
    for (int r = 0; r < 4; ++r) {
      const double scale = 1.0 + fd.row(r).cwiseAbs().maxCoeff();
      CHECK((t.h_L(r).derivatives().head<8>() - fd.row(r).transpose()).cwiseAbs().maxCoeff() < 1e-5 * scale);
    }
    const Eigen::MatrixXd fdM = test::jacobian(
        [&](const Eigen::Matrix<double, 8, 1>& s) {
          const Eigen::Matrix4d M = cd.terms(s.head<4>(), s.tail<4>(), 500.0).M_L;
          return Eigen::Map<const Eigen::Matrix<double, 16, 1>>(M.data()).eval();
        },
        x);
    for (int k = 0; k < 16; ++k) {
      const double scale = 1.0 + fdM.row(k).cwiseAbs().maxCoeff();
      CHECK((t.M_L(k).derivatives().head<8>() - fdM.row(k).transpose()).cwiseAbs().maxCoeff() < 1e-5 * scale);
    }
  }
}

TEST_CASE("inverse_dynamics_jacobian: u = M_L v + h_L and its Jacobians against finite differences", "[cylinder_dynamics][derivatives]") {
  ON_BOTH_MACHINES();
  const CylinderDynamics& cd = machine().cylinder_dynamics();
  std::mt19937 rng(45);
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(50, 45, 1e-2)) {
    const Eigen::Vector4d Ld = test::random_velocity(rng, 0.3), v = test::random_velocity(rng, 1.0);
    CylinderDynamics::InverseDynamicsJacobian J;
    cd.inverse_dynamics_jacobian(L, Ld, v, 600.0, J);
    const auto t = cd.terms(L, Ld, 600.0);
    CHECK((J.u - (t.M_L * v + t.h_L)).cwiseAbs().maxCoeff() < 1e-6 * (1.0 + J.u.cwiseAbs().maxCoeff()));
    CHECK((J.du_dv - t.M_L).cwiseAbs().maxCoeff() < 1e-6 * t.M_L.cwiseAbs().maxCoeff());
    Eigen::Matrix<double, 8, 1> x;
    x << L, Ld;
    const Eigen::MatrixXd fd = test::jacobian(
        [&](const Eigen::Matrix<double, 8, 1>& s) { return cd.inverse_dynamics(s.head<4>(), s.tail<4>(), v, 600.0); }, x);
    for (int r = 0; r < 4; ++r)
      CHECK((J.du_dx.row(r) - fd.row(r)).cwiseAbs().maxCoeff() < 1e-5 * (1.0 + fd.row(r).cwiseAbs().maxCoeff()));
  }
}

TEST_CASE("inverse_dynamics_jacobian (chain rule on joint-space partials) equals AD through inverse_dynamics", "[cylinder_dynamics][autodiff]") {
  // Forward-mode AD in all 12 directions through the templated inverse dynamics, an evaluation
  // that shares no derivative code with the analytic Jacobian. Near the stroke ends too.
  ON_BOTH_MACHINES();
  using AD = AD12;
  const CylinderDynamics& cd = machine().cylinder_dynamics();
  std::mt19937 rng(47);
  for (const double payload : {0.0, 1800.0}) {
    for (const Eigen::Vector4d& L : test::random_cylinder_lengths(40, 47, 1e-4)) {
      const Eigen::Vector4d Ld = test::random_velocity(rng, 0.4), v = test::random_velocity(rng, 1.5);
      Vector4<AD> La, Lda, va;
      for (int i = 0; i < 4; ++i) {
        La(i) = AD(L(i), 12, i);
        Lda(i) = AD(Ld(i), 12, 4 + i);
        va(i) = AD(v(i), 12, 8 + i);
      }
      const Vector4<AD> u = cd.inverse_dynamics(La, Lda, va, payload);
      CylinderDynamics::InverseDynamicsJacobian J;
      cd.inverse_dynamics_jacobian(L, Ld, v, payload, J);
      for (int r = 0; r < 4; ++r) {
        const Eigen::Matrix<double, 12, 1> g = u(r).derivatives();
        const double scale = g.cwiseAbs().maxCoeff();
        CHECK(std::abs(J.u(r) - u(r).value()) < 1e-12 * (1.0 + std::abs(u(r).value())));
        CHECK((J.du_dx.row(r).transpose() - g.head<8>()).cwiseAbs().maxCoeff() < 1e-10 * scale);
        CHECK((J.du_dv.row(r).transpose() - g.tail<4>()).cwiseAbs().maxCoeff() < 1e-10 * scale);
      }
    }
  }
}

TEST_CASE("terms_jacobian: dM_L/dq_L and dh_L/dx against finite differences", "[cylinder_dynamics][derivatives]") {
  ON_BOTH_MACHINES();
  const CylinderDynamics& cd = machine().cylinder_dynamics();
  std::mt19937 rng(46);
  for (const Eigen::Vector4d& L : test::random_cylinder_lengths(50, 46, 1e-2)) {
    const Eigen::Vector4d Ld = test::random_velocity(rng, 0.3);
    CylinderDynamics::TermsJacobian J;
    cd.terms_jacobian(L, Ld, 300.0, J);
    const auto t = cd.terms(L, Ld, 300.0);
    CHECK((J.M_L - t.M_L).cwiseAbs().maxCoeff() < 1e-9 * t.M_L.cwiseAbs().maxCoeff());
    CHECK((J.h_L - t.h_L).cwiseAbs().maxCoeff() < 1e-9 * (1.0 + t.h_L.cwiseAbs().maxCoeff()));
    Eigen::Matrix<double, 8, 1> x;
    x << L, Ld;
    const Eigen::MatrixXd fd = test::jacobian(
        [&](const Eigen::Matrix<double, 8, 1>& s) { return cd.terms(s.head<4>(), s.tail<4>(), 300.0).h_L; }, x);
    for (int r = 0; r < 4; ++r)
      CHECK((J.dh_L_dx.row(r) - fd.row(r)).cwiseAbs().maxCoeff() < 1e-5 * (1.0 + fd.row(r).cwiseAbs().maxCoeff()));
    for (int j = 0; j < 4; ++j) {
      const Eigen::MatrixXd fdM = test::derivative(
          [&](double y) {
            Eigen::Vector4d Ly = L;
            Ly(j) = y;
            const Eigen::Matrix4d M = cd.terms(Ly, Ld, 300.0).M_L;
            return Eigen::Map<const Eigen::Matrix<double, 16, 1>>(M.data()).eval();
          },
          L(j));
      const Eigen::Map<const Eigen::Matrix<double, 16, 1>> an(J.dM_L_dq_L[j].data());
      CHECK((an - fdM).cwiseAbs().maxCoeff() < 1e-5 * (1.0 + fdM.cwiseAbs().maxCoeff()));
    }
  }
}
