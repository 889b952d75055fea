#include "support/finite_diff.hpp"
#include "support/linear_algebra.hpp"
#include "support/model_fixtures.hpp"

#include <Eigen/LU>
#include <catch2/catch.hpp>
#include <unsupported/Eigen/AutoDiff>

using namespace excaplan;
using excaplan::test::default_model;

namespace {

using excaplan::test::machine;
const JointDynamics& dyn() { return machine().joint_dynamics(); }

/// The Lagrangian's equations of motion by finite differences of T and V only:
/// tau = d/dt dT/dqdot - dT/dq + dV/dq, along q(t) = q + t qdot + t^2/2 qddot.
Eigen::Vector4d lagrange_by_fd(const Eigen::Vector4d& q, const Eigen::Vector4d& qd, const Eigen::Vector4d& qdd,
                               double payload) {
  auto T = [&](const Eigen::Vector4d& x, const Eigen::Vector4d& xd) { return dyn().kinetic_energy(x, xd, payload); };
  auto p = [&](double t) {  // generalized momentum dT/dqdot along the path
    const Eigen::Vector4d x = q + t * qd + 0.5 * t * t * qdd, xd = qd + t * qdd;
    return Eigen::Vector4d(test::jacobian([&](const Eigen::Vector4d& v) { return T(x, v); }, xd).transpose());
  };
  const Eigen::Vector4d dp_dt = test::derivative(p, 0.0);
  const Eigen::Vector4d dT_dq = test::jacobian([&](const Eigen::Vector4d& x) { return T(x, qd); }, q).transpose();
  const Eigen::Vector4d dV_dq =
      test::jacobian([&](const Eigen::Vector4d& x) { return dyn().potential_energy(x, payload); }, q).transpose();
  return dp_dt - dT_dq + dV_dq;
}

}  // namespace

TEST_CASE("M_theta is symmetric positive definite over the region, with and without payload", "[dynamics]") {
  ON_BOTH_MACHINES();
  for (const Eigen::Vector4d& q : test::random_joint_angles(500, 31)) {
    for (double payload : {0.0, 2300.0}) {
      const Eigen::Matrix4d M = dyn().mass_matrix(q, payload);
      CHECK((M - M.transpose()).cwiseAbs().maxCoeff() == 0.0);
      CHECK(test::min_symmetric_eigenvalue(M) > 0.0);
    }
  }
}

TEST_CASE("dM/dq matches finite differences of M", "[dynamics][derivatives]") {
  ON_BOTH_MACHINES();
  for (const Eigen::Vector4d& q : test::random_joint_angles(100, 32)) {
    const auto d = dyn().mass_matrix_derivatives(q, 1000.0);
    for (int i = 0; i < 4; ++i) {
      const Eigen::MatrixXd fd = test::derivative(
          [&](double t) {
            Eigen::Vector4d x = q;
            x(i) = t;
            const Eigen::Matrix4d M = dyn().mass_matrix(x, 1000.0);
            return Eigen::Map<const Eigen::Matrix<double, 16, 1>>(M.data()).eval();
          },
          q(i));
      const Eigen::Map<const Eigen::Matrix<double, 16, 1>> an(d.dM[i].data());
      CHECK((an - fd).cwiseAbs().maxCoeff() < 1e-6 * std::max(1.0, an.cwiseAbs().maxCoeff()));
    }
  }
}

TEST_CASE("G_theta is the gradient of the potential energy", "[dynamics][derivatives]") {
  ON_BOTH_MACHINES();
  for (const Eigen::Vector4d& q : test::random_joint_angles(100, 33)) {
    const Eigen::MatrixXd fd =
        test::jacobian([&](const Eigen::Vector4d& x) { return dyn().potential_energy(x, 500.0); }, q);
    CHECK((dyn().gravity(q, 500.0) - Eigen::Vector4d(fd.transpose())).cwiseAbs().maxCoeff() < 1e-4);
    CHECK(dyn().gravity(q)(kSwing) == 0.0);  // level ground
  }
}

TEST_CASE("Mdot = C + C^T and Mdot - 2C is skew-symmetric", "[dynamics]") {
  ON_BOTH_MACHINES();
  std::mt19937 rng(34);
  for (const Eigen::Vector4d& q : test::random_joint_angles(200, 34)) {
    const Eigen::Vector4d qd = test::random_velocity(rng, 1.0);
    const Eigen::Matrix4d C = dyn().coriolis_matrix(q, qd, 800.0);
    const Eigen::MatrixXd Mdot_fd = test::derivative(
        [&](double t) {
          const Eigen::Matrix4d M = dyn().mass_matrix(Eigen::Vector4d(q + t * qd), 800.0);
          return Eigen::Map<const Eigen::Matrix<double, 16, 1>>(M.data()).eval();
        },
        0.0);
    const Eigen::Matrix4d Mdot = Eigen::Map<const Eigen::Matrix4d>(Mdot_fd.data());
    const double scale = Mdot.cwiseAbs().maxCoeff() + 1.0;
    CHECK((Mdot - C - C.transpose()).cwiseAbs().maxCoeff() < 1e-6 * scale);
    const Eigen::Matrix4d N = Mdot - 2.0 * C;
    CHECK((N + N.transpose()).cwiseAbs().maxCoeff() < 1e-6 * scale);
  }
}

TEST_CASE("inverse dynamics equals the Lagrangian's equations of motion", "[dynamics]") {
  ON_BOTH_MACHINES();
  std::mt19937 rng(35);
  for (const Eigen::Vector4d& q : test::random_joint_angles(30, 35, 0.05)) {
    const Eigen::Vector4d qd = test::random_velocity(rng, 0.8), qdd = test::random_velocity(rng, 2.0);
    const Eigen::Vector4d tau = dyn().inverse_dynamics(q, qd, qdd, 1500.0);
    const Eigen::Vector4d ref = lagrange_by_fd(q, qd, qdd, 1500.0);
    CHECK((tau - ref).cwiseAbs().maxCoeff() < 1e-4 * (1.0 + ref.cwiseAbs().maxCoeff()));
    // C qdot + G through the matrix form and the vector form agree.
    const JointSpaceTerms<double> t = dyn().terms(q, qd, 1500.0);
    CHECK((t.nonlinear_effects(qd) - dyn().nonlinear_effects(q, qd, 1500.0)).cwiseAbs().maxCoeff() < 1e-8);
  }
}

TEST_CASE("swing and pitch are coupled: swinging loads the boom, reaching loads the swing", "[dynamics]") {
  ON_BOTH_MACHINES();
  const Eigen::Vector4d q(0.0, -0.4, 1.6, 1.0);
  // Centrifugal: a swing rate pushes the boom outward (a torque about the boom foot).
  const Eigen::Vector4d h_swing = dyn().nonlinear_effects(q, Eigen::Vector4d(0.8, 0, 0, 0)) - dyn().gravity(q);
  CHECK(std::abs(h_swing(kBoom)) > 100.0);
  // Coriolis: lowering the boom while swinging changes the swing momentum.
  const Eigen::Vector4d h_both = dyn().nonlinear_effects(q, Eigen::Vector4d(0.8, 0.3, 0, 0)) - dyn().gravity(q);
  CHECK(std::abs(h_both(kSwing)) > 100.0);
  // Reach changes the swing inertia.
  CHECK(dyn().mass_matrix(Eigen::Vector4d(0, -0.4, 0.6, 0.5))(0, 0) >
        dyn().mass_matrix(Eigen::Vector4d(0, -0.4, 2.6, 0.5))(0, 0));
}

TEST_CASE("forward dynamics inverts inverse dynamics", "[dynamics]") {
  ON_BOTH_MACHINES();
  std::mt19937 rng(36);
  for (const Eigen::Vector4d& q : test::random_joint_angles(200, 36)) {
    const Eigen::Vector4d qd = test::random_velocity(rng), qdd = test::random_velocity(rng, 3.0);
    const Eigen::Vector4d tau = dyn().inverse_dynamics(q, qd, qdd, 300.0);
    CHECK((dyn().forward_dynamics(q, qd, tau, 300.0) - qdd).cwiseAbs().maxCoeff() < 1e-8);
  }
}

TEST_CASE("the passive plant conserves energy (u = 0, RK4 at 1 ms for 2 s)", "[dynamics][energy]") {
  ON_BOTH_MACHINES();
  const double payload = 1200.0;
  Eigen::Matrix<double, 8, 1> x;
  x << 0.3, -0.3, 1.7, 0.9, 0.6, 0.2, -0.4, 0.5;
  auto f = [&](const Eigen::Matrix<double, 8, 1>& s) {
    Eigen::Matrix<double, 8, 1> d;
    d.head<4>() = s.tail<4>();
    d.tail<4>() = dyn().forward_dynamics(s.head<4>(), s.tail<4>(), Eigen::Vector4d::Zero(), payload);
    return d;
  };
  auto energy = [&](const Eigen::Matrix<double, 8, 1>& s) {
    return dyn().kinetic_energy(s.head<4>(), s.tail<4>(), payload) + dyn().potential_energy(s.head<4>(), payload);
  };
  const double E0 = energy(x);
  double max_kinetic = 0.0, max_drift = 0.0;
  const double dt = 1e-3;
  for (int i = 0; i < 2000; ++i) {
    const auto k1 = f(x), k2 = f(x + 0.5 * dt * k1), k3 = f(x + 0.5 * dt * k2), k4 = f(x + dt * k3);
    x += dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4);
    max_kinetic = std::max(max_kinetic, dyn().kinetic_energy(x.head<4>(), x.tail<4>(), payload));
    max_drift = std::max(max_drift, std::abs(energy(x) - E0));
  }
  REQUIRE(max_kinetic > 1e4);  // the arm really fell and swung
  CHECK(max_drift / std::abs(E0) < 1e-6);
  CHECK(max_drift / max_kinetic < 1e-6);
}

TEST_CASE("static holding forces balance gravity", "[dynamics]") {
  ON_BOTH_MACHINES();
  const Model& m = machine();
  for (const Eigen::Vector4d& q : test::random_joint_angles(100, 37)) {
    // Cylinder forces u that hold the machine still: J_theta^T u = G.
    const Eigen::Matrix4d Jt = m.linkage().jacobian_theta(q);
    const Eigen::Vector4d G = dyn().gravity(q, 1000.0);
    const Eigen::Vector4d u = Jt.transpose().lu().solve(G);
    CHECK(dyn().forward_dynamics(q, Eigen::Vector4d::Zero(), Eigen::Vector4d(Jt.transpose() * u), 1000.0)
              .cwiseAbs()
              .maxCoeff() < 1e-9);
    // Virtual work: a small motion against the held load does the work of raising the masses.
    const Eigen::Vector4d dq(0.0, 1e-6, -2e-6, 1.5e-6);
    const double dV = dyn().potential_energy(Eigen::Vector4d(q + dq), 1000.0) - dyn().potential_energy(q, 1000.0);
    CHECK(u.dot(Jt * dq) == Approx(dV).epsilon(1e-3).margin(1e-6));
  }
  // A raised, stretched arm needs the boom cylinder to push (extend).
  const Eigen::Vector4d q(0.0, -0.3, 1.0, 0.5);
  const Eigen::Vector4d u = m.linkage().jacobian_theta(q).transpose().lu().solve(dyn().gravity(q));
  CHECK(u(kBoom) > 0.0);
}

TEST_CASE("payload adds its mass at the bucket", "[dynamics]") {
  excaplan::test::g_machine_under_test = &default_model();  // the formula below has no lateral offset
  const Eigen::Vector4d q(0.0, 0.2, 1.2, 1.5);
  const double m = 1800.0;
  // Gravity difference equals the payload's weight moment about each joint.
  const Geometry& g = default_model().geometry();
  const auto pose = chain_pose(g, q);
  const Eigen::Vector3d c3 = default_model().parameters().payload.com_in_bucket;
  const Eigen::Vector2d c = pose.bucket_pin + rotate(pose.link_angle(2), Eigen::Vector2d(c3(0), c3(2)));
  const Eigen::Vector4d dG = dyn().gravity(q, m) - dyn().gravity(q);
  for (int j = 1; j < 4; ++j) CHECK(dG(j) == Approx(m * 9.81 * perp(Eigen::Vector2d(c - pose.joint_origin(j)))(1)));
  const Eigen::Matrix4d dM = dyn().mass_matrix(q, m) - dyn().mass_matrix(q);
  CHECK(dM(0, 0) == Approx(m * c(0) * c(0)));
}

TEST_CASE("AutoDiffScalar through the dynamics equals the analytic dM/dq", "[dynamics][autodiff]") {
  ON_BOTH_MACHINES();
  using AD = Eigen::AutoDiffScalar<Eigen::Vector4d>;
  for (const Eigen::Vector4d& q : test::random_joint_angles(20, 38)) {
    Vector4<AD> qa;
    for (int i = 0; i < 4; ++i) qa(i) = AD(q(i), 4, i);
    const Matrix4<AD> M = dyn().mass_matrix(qa, 700.0);
    const auto d = dyn().mass_matrix_derivatives(q, 700.0);
    for (int i = 0; i < 4; ++i)
      for (int r = 0; r < 4; ++r)
        for (int c = 0; c < 4; ++c) CHECK(M(r, c).derivatives()(i) == Approx(d.dM[i](r, c)).margin(1e-8));
    // The whole inverse dynamics compiles with AD types too.
    const Vector4<AD> tau = dyn().inverse_dynamics(qa, Vector4<AD>::Constant(AD(0.1)), Vector4<AD>::Zero(), 700.0);
    CHECK(std::isfinite(tau(1).value()));
    const Eigen::MatrixXd fd = test::jacobian(
        [&](const Eigen::Vector4d& x) {
          return dyn().inverse_dynamics(x, Eigen::Vector4d::Constant(0.1), Eigen::Vector4d::Zero(), 700.0);
        },
        q);
    for (int r = 0; r < 4; ++r) CHECK((tau(r).derivatives() - fd.row(r).transpose()).cwiseAbs().maxCoeff() < 1e-3);
  }
}

TEST_CASE("body-by-body inverse dynamics equals M qddot + h from dM/dq, and its partials", "[dynamics][derivatives]") {
  ON_BOTH_MACHINES();
  std::mt19937 rng(36);
  for (const double payload : {0.0, 2100.0}) {
    for (const Eigen::Vector4d& q : test::random_joint_angles(25, 36, 0.05)) {
      const Eigen::Vector4d qd = test::random_velocity(rng, 0.8), qdd = test::random_velocity(rng, 2.0);
      // Two derivations of the same equations: the mass matrix and its derivatives (Christoffel
      // form) against each body's Lagrange equations projected on the joints.
      const Eigen::Vector4d via_mass_matrix =
          dyn().mass_matrix(q, payload) * qdd + dyn().nonlinear_effects(q, qd, payload);
      const Eigen::Vector4d tau = dyn().inverse_dynamics(q, qd, qdd, payload);
      CHECK((tau - via_mass_matrix).cwiseAbs().maxCoeff() < 1e-10 * via_mass_matrix.cwiseAbs().maxCoeff());

      const InverseDynamicsPartials<double> p = dyn().inverse_dynamics_partials(q, qd, qdd, payload);
      CHECK((p.tau - tau).cwiseAbs().maxCoeff() == 0.0);
      const Eigen::Matrix4d M = dyn().mass_matrix(q, payload);
      CHECK((p.M - M).cwiseAbs().maxCoeff() < 1e-10 * M.cwiseAbs().maxCoeff());
      const Eigen::Matrix4d fd =
          test::jacobian([&](const Eigen::Vector4d& w) { return dyn().inverse_dynamics(q, w, qdd, payload); }, qd);
      CHECK((p.dtau_dqdot - fd).cwiseAbs().maxCoeff() < 1e-6 * (1.0 + fd.cwiseAbs().maxCoeff()));
      // dtau/dq against the mass-matrix route differenced, so that no formula is shared.
      const Eigen::Matrix4d fd_q = test::jacobian(
          [&](const Eigen::Vector4d& x) {
            return Eigen::Vector4d(dyn().mass_matrix(x, payload) * qdd + dyn().nonlinear_effects(x, qd, payload));
          },
          q);
      CHECK(p.dtau_dq.col(0).cwiseAbs().maxCoeff() == 0.0);
      CHECK((p.dtau_dq - fd_q).cwiseAbs().maxCoeff() < 1e-6 * (1.0 + fd_q.cwiseAbs().maxCoeff()));
    }
  }
}
