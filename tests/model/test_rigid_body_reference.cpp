/// @file test_rigid_body_reference.cpp
/// @brief An independent rigid-body reference for JointDynamics (review tests.md H1 and H2).
///
/// Everything on the reference side is written here from docs/design.md (Frames and signs, The
/// machine) and the numbers of MachineParameters alone; it calls nothing of JointDynamics,
/// chain_pose, rotate, perp or cabin_to_base:
///   - each body's frame in F_B is R = Rz(psi) Ry(phi_k), phi_k the absolute pitch of its link
///     (0 for the upper structure), with the link origins chained from the boom foot along the
///     boom and arm chords; the COM is origin + R com (com = [x, y, z] in the link frame, y the
///     lateral offset);
///   - velocities are the derivatives of those positions and rotations along q(t) = q + t qdot,
///     taken by a complex step (q + i h qdot, h = 1e-20: a difference quotient without
///     cancellation, exact to roundoff), checked against real central differences below;
///   - omega in the body frame is vee(R^T Rdot); T = sum 1/2 m v.v + 1/2 omega^T I omega with the
///     full 3x3 inertia tensor about the COM (the parameters hold principal moments only);
///   - M from T by polarisation, V = sum m g z_COM, G = dV/dq, C qdot = Mdot qdot - 1/2 d/dq
///     (qdot^T M qdot), all derivatives of the reference's own T, M and V by five-point central
///     differences.
/// Both machines of tests/support/model_fixtures.hpp are checked: the default one and the one with
/// lateral centres of mass and three distinct principal moments on every body.

#include "support/model_fixtures.hpp"

#include <catch2/catch.hpp>

#include <array>
#include <cmath>
#include <complex>
#include <cstdio>
#include <random>
#include <vector>

using namespace excaplan;

namespace {

template <typename S>
using V3 = Eigen::Matrix<S, 3, 1>;
template <typename S>
using M3 = Eigen::Matrix<S, 3, 3>;
template <typename S>
using V4 = Eigen::Matrix<S, 4, 1>;
using cplx = std::complex<double>;

/// F_C is F_B turned by psi about +z (docs/design.md, Frames and signs).
template <typename S>
M3<S> rot_z(const S& a) {
  using std::cos;
  using std::sin;
  const S c = cos(a), s = sin(a), z(0), o(1);
  M3<S> R;
  R << c, -s, z, s, c, z, z, z, o;
  return R;
}

/// Right-handed rotation about +y: a positive angle turns +x toward -z (docs/design.md, Frames and
/// signs).
template <typename S>
M3<S> rot_y(const S& a) {
  using std::cos;
  using std::sin;
  const S c = cos(a), s = sin(a), z(0), o(1);
  M3<S> R;
  R << c, z, s, z, o, z, -s, z, c;
  return R;
}

struct Body {
  const char* name;
  double mass;
  Eigen::Vector3d com;      ///< in the link frame
  Eigen::Matrix3d inertia;  ///< about the COM, link-frame axes
  int link;                 ///< 0 upper structure (cabin frame), 1 boom, 2 arm, 3 bucket
};

template <typename S>
struct Frame {
  V3<S> origin;
  M3<S> R;
};

/// Five-point central difference (truncation h^4 f^(5)/30).
template <typename F>
auto d5(F&& f, double h) {
  using R = decltype(f(0.0));
  const R a = f(-2.0 * h), b = f(-h), c = f(h), d = f(2.0 * h);
  return R((a - 8.0 * b + 8.0 * c - d) / (12.0 * h));
}
constexpr double kStep = 1e-3;  // five-point step in rad: h^4 ~ 1e-12, roundoff ~ eps/h ~ 1e-13

class Reference {
 public:
  Reference(const MachineParameters& p, double payload_mass) : g_(p.gravity) {
    const Geometry& ge = p.geometry;
    foot_ << ge.boom_foot_in_cabin(0), 0.0, ge.boom_foot_in_cabin(1);  // planar [x, z] -> [x, 0, z]
    boom_ = ge.boom_length;
    arm_ = ge.arm_length;
    bucket_ = ge.bucket_length;
    auto add = [&](const char* n, const RigidBody& b, int link) {
      bodies_.push_back({n, b.mass, b.com, Eigen::Matrix3d(b.inertia_about_com.asDiagonal()), link});
    };
    add("upper", p.inertia.upper, 0);
    add("boom", p.inertia.boom, 1);
    add("arm", p.inertia.arm, 2);
    add("bucket", p.inertia.bucket, 3);
    bodies_.push_back({"payload", payload_mass, p.payload.com_in_bucket, Eigen::Matrix3d::Zero(), 3});
  }

  /// Link frames 0..3 in F_B, and the tip.
  template <typename S>
  std::array<Frame<S>, 4> frames(const V4<S>& q, V3<S>* tip = nullptr) const {
    const M3<S> Rz = rot_z(q(0));
    std::array<Frame<S>, 4> f;
    f[0] = {V3<S>::Zero(), Rz};
    const double chord[4] = {0.0, boom_, arm_, bucket_};
    V3<S> o = Rz * foot_.cast<S>();
    S phi(0);
    for (int k = 1; k <= 3; ++k) {
      phi += q(k);
      f[k] = {o, Rz * rot_y(phi)};
      o = o + f[k].R * V3<S>(S(chord[k]), S(0), S(0));
    }
    if (tip) *tip = o;
    return f;
  }

  template <typename S>
  V3<S> com(const std::array<Frame<S>, 4>& f, const Body& b) const {
    return f[b.link].origin + f[b.link].R * b.com.cast<S>();
  }

  /// T(q, qdot) from the positions and orientations differentiated along q + t qdot.
  double kinetic_energy(const Eigen::Vector4d& q, const Eigen::Vector4d& qd) const {
    constexpr double h = 1e-20;
    const V4<cplx> qc = q.cast<cplx>() + cplx(0.0, h) * qd.cast<cplx>();
    const auto f = frames(qc);
    double T = 0.0;
    for (const Body& b : bodies_) {
      const Eigen::Vector3d v = com(f, b).imag() / h;
      const Eigen::Matrix3d R = f[b.link].R.real(), Rdot = f[b.link].R.imag() / h;
      const Eigen::Matrix3d W = R.transpose() * Rdot;  // skew(omega_body)
      const Eigen::Vector3d w(0.5 * (W(2, 1) - W(1, 2)), 0.5 * (W(0, 2) - W(2, 0)), 0.5 * (W(1, 0) - W(0, 1)));
      T += 0.5 * b.mass * v.dot(v) + 0.5 * w.dot(b.inertia * w);
    }
    return T;
  }

  /// Linear and body-frame angular velocity of one body by real central differences along
  /// q + t qdot (the check of the complex step).
  std::pair<Eigen::Vector3d, Eigen::Vector3d> velocities_fd(const Eigen::Vector4d& q, const Eigen::Vector4d& qd,
                                                             const Body& b) const {
    const double h = 1e-5;
    const auto fp = frames<double>(q + h * qd), fm = frames<double>(q - h * qd), f0 = frames<double>(q);
    const Eigen::Vector3d v = (com(fp, b) - com(fm, b)) / (2.0 * h);
    const Eigen::Matrix3d W = f0[b.link].R.transpose() * (fp[b.link].R - fm[b.link].R) / (2.0 * h);
    return {v, Eigen::Vector3d(W(2, 1), W(0, 2), W(1, 0))};
  }

  /// M by polarisation of T: M_ii = 2 T(e_i), M_ij = T(e_i + e_j) - T(e_i) - T(e_j).
  Eigen::Matrix4d mass_matrix(const Eigen::Vector4d& q) const {
    Eigen::Matrix4d M;
    Eigen::Vector4d Ti;
    for (int i = 0; i < 4; ++i) Ti(i) = kinetic_energy(q, Eigen::Vector4d::Unit(i));
    for (int i = 0; i < 4; ++i) {
      M(i, i) = 2.0 * Ti(i);
      for (int j = i + 1; j < 4; ++j)
        M(i, j) = M(j, i) = kinetic_energy(q, Eigen::Vector4d(Eigen::Vector4d::Unit(i) + Eigen::Vector4d::Unit(j))) -
                            Ti(i) - Ti(j);
    }
    return M;
  }

  /// V = sum m g z_COM in F_B.
  double potential_energy(const Eigen::Vector4d& q) const {
    const auto f = frames(q);
    double V = 0.0;
    for (const Body& b : bodies_) V += b.mass * g_ * com(f, b)(2);
    return V;
  }

  /// G = dV/dq (the generalized force that holds the machine against gravity).
  Eigen::Vector4d gravity(const Eigen::Vector4d& q) const {
    Eigen::Vector4d G;
    for (int k = 0; k < 4; ++k)
      G(k) = d5([&](double s) { return potential_energy(Eigen::Vector4d(q + s * Eigen::Vector4d::Unit(k))); }, kStep);
    return G;
  }

  /// M qddot + C qdot + G with C qdot = Mdot qdot - 1/2 d/dq (qdot^T M qdot), from this M only.
  Eigen::Vector4d inverse_dynamics(const Eigen::Vector4d& q, const Eigen::Vector4d& qd, const Eigen::Vector4d& qdd,
                                   Eigen::Vector4d* scale = nullptr) const {
    const Eigen::Matrix4d M = mass_matrix(q);
    const Eigen::Matrix4d Mdot =
        d5([&](double t) { return Eigen::Matrix4d(mass_matrix(Eigen::Vector4d(q + t * qd))); }, kStep);
    Eigen::Vector4d dqMq;  // d/dq_k (qdot^T M qdot) = 2 dT/dq_k
    for (int k = 0; k < 4; ++k)
      dqMq(k) = 2.0 * d5([&](double s) { return kinetic_energy(Eigen::Vector4d(q + s * Eigen::Vector4d::Unit(k)), qd); },
                         kStep);
    const Eigen::Vector4d Mqdd = M * qdd, Mdq = Mdot * qd, G = gravity(q);
    if (scale)
      *scale = (M.cwiseAbs() * qdd.cwiseAbs()) + (Mdot.cwiseAbs() * qd.cwiseAbs()) + 0.5 * dqMq.cwiseAbs() +
               weight_moments(q);
    return Mqdd + Mdq - 0.5 * dqMq + G;
  }

  /// Per coordinate, g sum m_b rho_b: rho_b the distance of the COM from the joint's axis. The
  /// natural size of G_i, used to make errors relative.
  Eigen::Vector4d weight_moments(const Eigen::Vector4d& q) const {
    const auto f = frames(q);
    Eigen::Vector4d s = Eigen::Vector4d::Zero();
    for (const Body& b : bodies_) {
      const Eigen::Vector3d c = com(f, b);
      s(0) += b.mass * g_ * c.head<2>().norm();
      for (int k = 1; k <= b.link; ++k) s(k) += b.mass * g_ * (c - f[k].origin).norm();
    }
    return s;
  }

  const std::vector<Body>& bodies() const { return bodies_; }

 private:
  double g_;
  Eigen::Vector3d foot_;
  double boom_, arm_, bucket_;
  std::vector<Body> bodies_;
};

struct Machine {
  const char* name;
  MachineParameters parameters;
};

const Machine& machine(int i) {
  static const Machine machines[2] = {{"hx300l_class", hx300l_class()},
                                      {"lateral_com", test::lateral_com_machine()}};
  return machines[i];
}

/// max_ij |A_ij - B_ij| / sqrt(B_ii B_jj): each entry relative to the bound a PD matrix puts on it.
double mass_matrix_error(const Eigen::Matrix4d& A, const Eigen::Matrix4d& B) {
  double e = 0.0;
  for (int i = 0; i < 4; ++i)
    for (int j = 0; j < 4; ++j) e = std::max(e, std::abs(A(i, j) - B(i, j)) / std::sqrt(B(i, i) * B(j, j)));
  return e;
}

double vector_error(const Eigen::Vector4d& a, const Eigen::Vector4d& b, const Eigen::Vector4d& scale) {
  return ((a - b).cwiseAbs().array() / scale.array()).maxCoeff();
}

}  // namespace

TEST_CASE("the rigid-body reference follows the frames and signs and its velocities are right", "[dynamics][reference]") {
  const int which = GENERATE(0, 1);
  const MachineParameters& p = machine(which).parameters;
  INFO("machine " << machine(which).name);
  CHECK_NOTHROW(validate(p));
  const Reference ref(p, 1800.0);
  const Geometry& g = p.geometry;

  // Zero angles: every link along F_C's x, the tip at foot + the three chords.
  Eigen::Vector3d tip;
  ref.frames<double>(Eigen::Vector4d::Zero(), &tip);
  CHECK((tip - Eigen::Vector3d(g.boom_foot_in_cabin(0) + g.boom_length + g.arm_length + g.bucket_length, 0.0,
                               g.boom_foot_in_cabin(1)))
            .norm() < 1e-14);
  // theta_B < 0 raises the boom; a positive swing turns the cabin's x toward F_B's y.
  ref.frames<double>(Eigen::Vector4d(M_PI / 2, -0.5, 0.0, 0.0), &tip);
  const double reach = g.boom_length + g.arm_length + g.bucket_length;
  CHECK((tip - Eigen::Vector3d(0.0, g.boom_foot_in_cabin(0) + reach * std::cos(0.5),
                               g.boom_foot_in_cabin(1) + reach * std::sin(0.5)))
            .norm() < 1e-14);

  std::mt19937 rng(401 + which);
  const JointDynamics lib(p);
  for (const Eigen::Vector4d& q : test::random_joint_angles(50, 400 + which)) {
    // The library's tip (F_B) and potential energy are the same geometry (compared, not used).
    ref.frames<double>(q, &tip);
    CHECK((tip - tip_position_base(g, q)).norm() < 1e-12);
    CHECK(ref.potential_energy(q) == Approx(lib.potential_energy(q, 1800.0)).epsilon(1e-13));

    // Complex-step T against T from real central differences of the same positions/rotations.
    const Eigen::Vector4d qd = test::random_velocity(rng, 1.0);
    double T_fd = 0.0;
    for (const Body& b : ref.bodies()) {
      const auto [v, w] = ref.velocities_fd(q, qd, b);
      T_fd += 0.5 * b.mass * v.dot(v) + 0.5 * w.dot(b.inertia * w);
    }
    CHECK(ref.kinetic_energy(q, qd) == Approx(T_fd).epsilon(1e-8));
  }
}

TEST_CASE("M, T, G and inverse dynamics match the independent rigid-body reference", "[dynamics][reference]") {
  const int which = GENERATE(0, 1);
  const MachineParameters& p = machine(which).parameters;
  const JointDynamics lib(p);
  INFO("machine " << machine(which).name);
  std::mt19937 rng(410 + which);
  std::uniform_real_distribution<double> payload_mass(0.0, 2300.0);
  double e_M = 0.0, e_T = 0.0, e_G = 0.0, e_tau = 0.0, e_sym = 0.0;
  for (const Eigen::Vector4d& q : test::random_joint_angles(200, 420 + which, 0.0)) {
    const double payload = payload_mass(rng);
    const Reference ref(p, payload);
    const Eigen::Vector4d qd = test::random_velocity(rng, 1.0), qdd = test::random_velocity(rng, 2.0);

    const Eigen::Matrix4d M_ref = ref.mass_matrix(q), M = lib.mass_matrix(q, payload);
    e_M = std::max(e_M, mass_matrix_error(M, M_ref));
    e_sym = std::max(e_sym, mass_matrix_error(M_ref.transpose(), M_ref));
    const double T_ref = ref.kinetic_energy(q, qd);
    e_T = std::max(e_T, std::abs(lib.kinetic_energy(q, qd, payload) - T_ref) / T_ref);

    const Eigen::Vector4d G_ref = ref.gravity(q), W = ref.weight_moments(q);
    e_G = std::max(e_G, vector_error(lib.gravity(q, payload), G_ref, W));

    Eigen::Vector4d scale;
    const Eigen::Vector4d tau_ref = ref.inverse_dynamics(q, qd, qdd, &scale);
    e_tau = std::max(e_tau, vector_error(lib.inverse_dynamics(q, qd, qdd, payload), tau_ref, scale));
  }
  char report[200];
  std::snprintf(report, sizeof report, "max relative error: M %.2e, T %.2e, G %.2e, tau %.2e (M_ref asymmetry %.2e)",
                e_M, e_T, e_G, e_tau, e_sym);
  INFO(report);
  CHECK(e_M < 1e-10);
  CHECK(e_T < 1e-10);
  CHECK(e_G < 1e-10);
  CHECK(e_tau < 1e-9);
}

TEST_CASE("hand-computed single-body anchors (others massless)", "[dynamics][reference]") {
  const int which = GENERATE(0, 1);
  INFO("machine " << machine(which).name);
  const Eigen::Vector4d q(0.7, -0.5, 1.3, 0.4);
  const double gr = machine(which).parameters.gravity;

  // Only `keep` has mass and inertia.
  auto only = [&](RigidBody Inertia::*keep) {
    MachineParameters p = machine(which).parameters;
    for (RigidBody Inertia::*b : {&Inertia::upper, &Inertia::boom, &Inertia::arm, &Inertia::bucket})
      if (b != keep) p.inertia.*b = RigidBody{0.0, (p.inertia.*b).com, Eigen::Vector3d::Zero()};
    return p;
  };

  SECTION("boom: M00 = m (X^2 + y^2) + Ixx sin^2 + Izz cos^2, M01 = -m y dX/dtheta_B, M11 = Iyy + m |c|^2") {
    const MachineParameters p = only(&Inertia::boom);
    const RigidBody& b = p.inertia.boom;
    const double m = b.mass, cx = b.com(0), y = b.com(1), cz = b.com(2);
    const double Ixx = b.inertia_about_com(0), Iyy = b.inertia_about_com(1), Izz = b.inertia_about_com(2);
    const double t = q(1), s = std::sin(t), c = std::cos(t);
    const double X = p.geometry.boom_foot_in_cabin(0) + cx * c + cz * s, dX = -cx * s + cz * c;
    const double dZ = -cx * c - cz * s;  // Z = foot_z - cx sin t + cz cos t
    Eigen::Matrix4d M_hand = Eigen::Matrix4d::Zero();
    M_hand(0, 0) = m * (X * X + y * y) + Ixx * s * s + Izz * c * c;
    M_hand(0, 1) = M_hand(1, 0) = -m * y * dX;
    M_hand(1, 1) = Iyy + m * (cx * cx + cz * cz);
    const Eigen::Vector4d G_hand(0.0, m * gr * dZ, 0.0, 0.0);
    const Reference ref(p, 0.0);
    CHECK(mass_matrix_error(JointDynamics(p).mass_matrix(q), M_hand) < 1e-13);
    CHECK(mass_matrix_error(ref.mass_matrix(q), M_hand) < 1e-13);
    CHECK((JointDynamics(p).gravity(q) - G_hand).norm() < 1e-9 * std::abs(G_hand(1)));
    CHECK((ref.gravity(q) - G_hand).norm() < 1e-10 * std::abs(G_hand(1)));
  }

  SECTION("arm: pitch block Iyy + m r_j . r_k about the boom foot and the arm pin, swing row -m y dX/dtheta") {
    const MachineParameters p = only(&Inertia::arm);
    const RigidBody& b = p.inertia.arm;
    const double m = b.mass, cx = b.com(0), y = b.com(1), cz = b.com(2), Lb = p.geometry.boom_length;
    const double Ixx = b.inertia_about_com(0), Iyy = b.inertia_about_com(1), Izz = b.inertia_about_com(2);
    const double t1 = q(1), t2 = q(1) + q(2);
    // COM relative to the arm pin (r2) and to the boom foot (r1), planar [x, z] in F_C.
    const double r2x = cx * std::cos(t2) + cz * std::sin(t2), r2z = -cx * std::sin(t2) + cz * std::cos(t2);
    const double r1x = Lb * std::cos(t1) + r2x, r1z = -Lb * std::sin(t1) + r2z;
    const double X = p.geometry.boom_foot_in_cabin(0) + r1x;
    // dX/dtheta_B = r1z, dX/dtheta_A = r2z; dZ/dtheta_B = -r1x, dZ/dtheta_A = -r2x.
    Eigen::Matrix4d M_hand = Eigen::Matrix4d::Zero();
    M_hand(0, 0) = m * (X * X + y * y) + Ixx * std::pow(std::sin(t2), 2) + Izz * std::pow(std::cos(t2), 2);
    M_hand(0, 1) = M_hand(1, 0) = -m * y * r1z;
    M_hand(0, 2) = M_hand(2, 0) = -m * y * r2z;
    M_hand(1, 1) = Iyy + m * (r1x * r1x + r1z * r1z);
    M_hand(1, 2) = M_hand(2, 1) = Iyy + m * (r1x * r2x + r1z * r2z);
    M_hand(2, 2) = Iyy + m * (cx * cx + cz * cz);
    const Eigen::Vector4d G_hand(0.0, -m * gr * r1x, -m * gr * r2x, 0.0);
    const Reference ref(p, 0.0);
    CHECK(mass_matrix_error(JointDynamics(p).mass_matrix(q), M_hand) < 1e-13);
    CHECK(mass_matrix_error(ref.mass_matrix(q), M_hand) < 1e-13);
    CHECK((JointDynamics(p).gravity(q) - G_hand).norm() < 1e-9 * G_hand.norm());
    CHECK((ref.gravity(q) - G_hand).norm() < 1e-10 * G_hand.norm());
  }

  SECTION("upper structure: only M00 = Izz + m (x^2 + y^2)") {
    const MachineParameters p = only(&Inertia::upper);
    const RigidBody& b = p.inertia.upper;
    const double M00 = b.inertia_about_com(2) + b.mass * (b.com(0) * b.com(0) + b.com(1) * b.com(1));
    Eigen::Matrix4d M_lib = JointDynamics(p).mass_matrix(q), M_ref = Reference(p, 0.0).mass_matrix(q);
    CHECK(std::abs(M_lib(0, 0) - M00) < 1e-12 * M00);
    CHECK(std::abs(M_ref(0, 0) - M00) < 1e-12 * M00);
    M_lib(0, 0) = M_ref(0, 0) = 0.0;
    CHECK(M_lib.cwiseAbs().maxCoeff() == 0.0);
    CHECK(M_ref.cwiseAbs().maxCoeff() < 1e-12 * M00);
  }
}
