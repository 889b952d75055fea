#pragma once
/// @file dynamics.hpp
/// @brief Euler-Lagrange dynamics in joint space (eq. 2):
///        M_theta(q) qddot + C_theta(q, qdot) qdot + G_theta(q) = J_theta^T u + Delta.
///
/// Four rigid bodies (upper structure, boom, arm, bucket) plus an optional payload point mass in
/// the bucket. The swing joint turns the whole planar chain about +z, so the model is the full 3D
/// coupling: the swing inertia depends on the reach, and the pitch motion feeds Coriolis and
/// centrifugal terms into the swing and back. C_theta is the Christoffel form, so that
/// Mdot_theta = C_theta + C_theta^T (the momentum observer relies on it).

#include "excaplan/common.hpp"
#include "excaplan/detail/cholesky.hpp"
#include "excaplan/model/kinematics.hpp"
#include "excaplan/model/machine_parameters.hpp"

#include <array>
#include <cstddef>
#include <cmath>
#include <limits>

namespace excaplan {

/// Mass matrix, its partial derivatives and the gravity vector at one configuration.
template <typename Scalar>
struct MassMatrixDerivatives {
  Matrix4<Scalar> M;
  /// dM/dq_i for i = 0..3 (dM/dpsi is zero: the machine stands on level ground).
  std::array<Matrix4<Scalar>, 4> dM;
  Vector4<Scalar> G;
};

/// M_theta, C_theta and G_theta together.
template <typename Scalar>
struct JointSpaceTerms {
  Matrix4<Scalar> M;  ///< mass matrix M_theta
  Matrix4<Scalar> C;  ///< Coriolis matrix (Christoffel form)
  Vector4<Scalar> G;  ///< gravity vector
  /// h_theta = C qdot + G.
  template <typename D>
  Vector4<Scalar> nonlinear_effects(const Eigen::MatrixBase<D>& qdot) const { return C * qdot + G; }
};

/// Inverse dynamics tau = M qddot + C qdot + G with its partial derivatives.
template <typename Scalar>
struct InverseDynamicsPartials {
  Vector4<Scalar> tau;
  Matrix4<Scalar> dtau_dq;  ///< column 0 is zero: nothing depends on the swing angle
  Matrix4<Scalar> dtau_dqdot;
  Matrix4<Scalar> M;  ///< dtau/dqddot, the mass matrix
};

/// Joint-space rigid-body dynamics of one machine. The payload (soil in the bucket) is a point
/// mass at `payload.com_in_bucket`; its mass is an argument because it changes while digging.
class JointDynamics {
 public:
  JointDynamics() : JointDynamics(hx300l_class()) {}
  explicit JointDynamics(const MachineParameters& m)
      : geometry_(m.geometry), gravity_(m.gravity), upper_(m.inertia.upper),
        bodies_{m.inertia.boom, m.inertia.arm, m.inertia.bucket,
                RigidBody{0.0, m.payload.com_in_bucket, Eigen::Vector3d::Zero()}} {
    const RigidBody& u = upper_;
    upper_swing_inertia_ = u.inertia_about_com(2) + u.mass * (u.com(0) * u.com(0) + u.com(1) * u.com(1));
  }

  /// M_theta, all dM/dq_i and G_theta in one pass.
  template <typename Derived>
  MassMatrixDerivatives<typename Derived::Scalar> mass_matrix_derivatives(
      const Eigen::MatrixBase<Derived>& q, double payload_mass = 0.0) const {
    using Scalar = typename Derived::Scalar;
    const ChainPose<Scalar> pose = chain_pose(geometry_, q);
    MassMatrixDerivatives<Scalar> out;
    Matrix4<Scalar>& M = out.M;
    M.setZero();
    for (auto& d : out.dM) d.setZero();
    out.G.setZero();
    M(0, 0) = Scalar(upper_swing_inertia_);

    for (int b = 0; b < 4; ++b) {
      if (b == 3 && payload_mass == 0.0) continue;
      const PlacedBody<Scalar> body = place(pose, b, payload_mass);
      const double m = body.mass, y = body.y, Ixx = body.Ixx, Iyy = body.Iyy, Izz = body.Izz;
      const int f = body.joint;
      const Scalar &s = body.s, &co = body.co;
      const Vector2<Scalar>& c = body.com;

      // Lever arms r_j = c - o_j and planar Jacobian columns a_j = perp(r_j).
      std::array<Vector2<Scalar>, 4> r, a;
      for (int j = 1; j <= f; ++j) {
        r[j] = c - pose.joint_origin(j);
        a[j] = perp(r[j]);
      }

      // Swing inertia: m (x^2 + y^2) + Ixx sin^2(phi) + Izz cos^2(phi).
      M(0, 0) += Scalar(m) * (c(0) * c(0) + Scalar(y * y)) + Scalar(Ixx) * s * s + Scalar(Izz) * co * co;
      const Scalar sin2 = Scalar(2) * s * co;
      for (int l = 1; l <= f; ++l) {
        out.dM[l](0, 0) += Scalar(2 * m) * c(0) * a[l](0) + Scalar(Ixx - Izz) * sin2;
        out.G(l) += Scalar(m * gravity_) * a[l](1);
      }
      for (int j = 1; j <= f; ++j) {
        // Swing-pitch coupling through an off-plane centre of mass: -m y dx/dtheta_j.
        if (y != 0.0) {
          M(0, j) -= Scalar(m * y) * a[j](0);
          for (int l = 1; l <= f; ++l) out.dM[l](0, j) += Scalar(m * y) * r[std::max(j, l)](0);
        }
        for (int k = j; k <= f; ++k) {
          M(j, k) += Scalar(m) * a[j].dot(a[k]) + Scalar(Iyy);
          // da_j/dtheta_l = -r_max(j,l).
          for (int l = 1; l <= f; ++l)
            out.dM[l](j, k) -= Scalar(m) * (r[std::max(j, l)].dot(a[k]) + a[j].dot(r[std::max(k, l)]));
        }
      }
    }
    for (int j = 0; j < 4; ++j)
      for (int k = 0; k < j; ++k) {
        M(j, k) = M(k, j);
        for (int l = 1; l < 4; ++l) out.dM[l](j, k) = out.dM[l](k, j);
      }
    return out;
  }

  /// M_theta(q).
  template <typename Derived>
  Matrix4<typename Derived::Scalar> mass_matrix(const Eigen::MatrixBase<Derived>& q,
                                                double payload_mass = 0.0) const {
    return mass_matrix_derivatives(q, payload_mass).M;
  }

  /// G_theta(q) = dV/dq.
  template <typename Derived>
  Vector4<typename Derived::Scalar> gravity(const Eigen::MatrixBase<Derived>& q, double payload_mass = 0.0) const {
    return mass_matrix_derivatives(q, payload_mass).G;
  }

  /// C_theta from the Christoffel symbols of the first kind:
  /// C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qdot_i.
  template <typename Scalar, typename D>
  static Matrix4<Scalar> coriolis_from(const MassMatrixDerivatives<Scalar>& d, const Eigen::MatrixBase<D>& qdot) {
    Matrix4<Scalar> Mdot = Matrix4<Scalar>::Zero();
    for (int i = 1; i < 4; ++i) Mdot += d.dM[i] * qdot(i);
    Matrix4<Scalar> C = Scalar(0.5) * Mdot;
    for (int k = 0; k < 4; ++k)
      for (int j = 0; j < 4; ++j) {
        Scalar acc = Scalar(0);
        for (int i = 0; i < 4; ++i) acc += (d.dM[j](k, i) - d.dM[k](i, j)) * qdot(i);
        C(k, j) += Scalar(0.5) * acc;
      }
    return C;
  }

  /// M_theta, C_theta and G_theta at (q, qdot).
  template <typename D1, typename D2>
  JointSpaceTerms<typename D1::Scalar> terms(const Eigen::MatrixBase<D1>& q, const Eigen::MatrixBase<D2>& qdot,
                                             double payload_mass = 0.0) const {
    const auto d = mass_matrix_derivatives(q, payload_mass);
    return {d.M, coriolis_from(d, qdot), d.G};
  }

  /// C_theta(q, qdot).
  template <typename D1, typename D2>
  Matrix4<typename D1::Scalar> coriolis_matrix(const Eigen::MatrixBase<D1>& q, const Eigen::MatrixBase<D2>& qdot,
                                               double payload_mass = 0.0) const {
    return coriolis_from(mass_matrix_derivatives(q, payload_mass), qdot);
  }

  /// h_theta = C qdot + G, computed as Mdot qdot - 1/2 [qdot^T dM/dq_k qdot]_k + G.
  template <typename Scalar, typename D>
  static Vector4<Scalar> nonlinear_effects_from(const MassMatrixDerivatives<Scalar>& d,
                                                const Eigen::MatrixBase<D>& qdot) {
    Vector4<Scalar> h = d.G;
    for (int i = 1; i < 4; ++i) {
      const Vector4<Scalar> dMi_qdot = d.dM[i] * qdot;
      h += dMi_qdot * qdot(i);
      h(i) -= Scalar(0.5) * qdot.dot(dMi_qdot);
    }
    return h;
  }

  /// h_theta(q, qdot) = C_theta qdot + G_theta.
  template <typename D1, typename D2>
  Vector4<typename D1::Scalar> nonlinear_effects(const Eigen::MatrixBase<D1>& q, const Eigen::MatrixBase<D2>& qdot,
                                                 double payload_mass = 0.0) const {
    return nonlinear_effects_from(mass_matrix_derivatives(q, payload_mass), qdot);
  }

  /// Inverse dynamics: generalized joint forces M qddot + C qdot + G, body by body (each
  /// body's Lagrange equations projected on the joints) without forming M or dM/dq, which makes
  /// it several times cheaper than M qddot + nonlinear_effects() (docs/design.md, The model's
  /// inverse dynamics).
  template <typename D1, typename D2, typename D3>
  Vector4<typename D1::Scalar> inverse_dynamics(const Eigen::MatrixBase<D1>& q, const Eigen::MatrixBase<D2>& qdot,
                                                const Eigen::MatrixBase<D3>& qddot, double payload_mass = 0.0) const {
    InverseDynamicsPartials<typename D1::Scalar> out;
    body_by_body<false>(chain_pose(geometry_, q), qdot, qddot, payload_mass, out);
    return out.tau;
  }

  /// inverse_dynamics() at a chain pose computed already (e.g. from a LinkageState).
  template <typename Scalar, typename D2, typename D3>
  Vector4<Scalar> inverse_dynamics(const ChainPose<Scalar>& pose, const Eigen::MatrixBase<D2>& qdot,
                                   const Eigen::MatrixBase<D3>& qddot, double payload_mass = 0.0) const {
    InverseDynamicsPartials<Scalar> out;
    body_by_body<false>(pose, qdot, qddot, payload_mass, out);
    return out.tau;
  }

  /// inverse_dynamics() with dtau/dq, dtau/dqdot and M from the same pass (O(bodies x joints^2)).
  template <typename D1, typename D2, typename D3>
  InverseDynamicsPartials<typename D1::Scalar> inverse_dynamics_partials(const Eigen::MatrixBase<D1>& q,
      const Eigen::MatrixBase<D2>& qdot, const Eigen::MatrixBase<D3>& qddot, double payload_mass = 0.0) const {
    return inverse_dynamics_partials(chain_pose(geometry_, q), qdot, qddot, payload_mass);
  }

  /// inverse_dynamics_partials() at a chain pose computed already.
  template <typename Scalar, typename D2, typename D3>
  InverseDynamicsPartials<Scalar> inverse_dynamics_partials(const ChainPose<Scalar>& pose,
      const Eigen::MatrixBase<D2>& qdot, const Eigen::MatrixBase<D3>& qddot, double payload_mass = 0.0) const {
    InverseDynamicsPartials<Scalar> out;
    body_by_body<true>(pose, qdot, qddot, payload_mass, out);
    return out;
  }

  /// Forward dynamics: qddot = M^-1 (tau - h), tau the generalized joint force J_theta^T u + Delta.
  template <typename D1, typename D2, typename D3>
  Vector4<typename D1::Scalar> forward_dynamics(const Eigen::MatrixBase<D1>& q, const Eigen::MatrixBase<D2>& qdot,
                                                const Eigen::MatrixBase<D3>& tau, double payload_mass = 0.0) const {
    using Scalar = typename D1::Scalar;
    const auto d = mass_matrix_derivatives(q, payload_mass);
    const Vector4<Scalar> rhs = tau - nonlinear_effects_from(d, qdot);
    Vector4<Scalar> qddot;
    if (!detail::spd_solve(d.M, rhs, qddot)) qddot.setConstant(Scalar(std::numeric_limits<double>::quiet_NaN()));
    return qddot;
  }

  /// Kinetic energy 1/2 qdot^T M qdot.
  template <typename D1, typename D2>
  typename D1::Scalar kinetic_energy(const Eigen::MatrixBase<D1>& q, const Eigen::MatrixBase<D2>& qdot,
                                     double payload_mass = 0.0) const {
    return typename D1::Scalar(0.5) * qdot.dot(mass_matrix(q, payload_mass) * qdot);
  }

  /// Potential energy sum m g z of all bodies (zero at z = 0 of F_C).
  template <typename Derived>
  typename Derived::Scalar potential_energy(const Eigen::MatrixBase<Derived>& q, double payload_mass = 0.0) const {
    using Scalar = typename Derived::Scalar;
    const ChainPose<Scalar> pose = chain_pose(geometry_, q);
    Scalar V = Scalar(upper_.mass * gravity_ * upper_.com(2));
    for (int b = 0; b < 4; ++b) {
      const double m = b == 3 ? payload_mass : bodies_[b].mass;
      const int f = b < 3 ? b + 1 : 3;
      const Vector2<Scalar> c = pose.joint_origin(f) + rotate(pose.link_cos(f - 1), pose.link_sin(f - 1),
          Vector2<Scalar>(Scalar(bodies_[b].com(0)), Scalar(bodies_[b].com(2))));
      V += Scalar(m * gravity_) * c(1);
    }
    return V;
  }

  const Geometry& geometry() const { return geometry_; }
  double gravity_acceleration() const { return gravity_; }

 private:
  /// One body at a pose: its mass (the payload's given), the pitch joint that carries it, its
  /// link's sin and cos, its centre of mass in the plane and its off-plane offset and inertia.
  template <typename Scalar>
  struct PlacedBody {
    double mass, y, Ixx, Iyy, Izz;
    int joint;
    Scalar s, co;
    Vector2<Scalar> com;
  };
  template <typename Scalar>
  PlacedBody<Scalar> place(const ChainPose<Scalar>& pose, int b, double payload_mass) const {
    const RigidBody& body = bodies_[static_cast<std::size_t>(b)];
    PlacedBody<Scalar> out;
    out.mass = b == 3 ? payload_mass : body.mass;
    out.joint = b < 3 ? b + 1 : 3;
    out.s = pose.link_sin(out.joint - 1);
    out.co = pose.link_cos(out.joint - 1);
    out.com = pose.joint_origin(out.joint) +
              rotate(out.co, out.s, Vector2<Scalar>(Scalar(body.com(0)), Scalar(body.com(2))));
    out.y = body.com(1);
    out.Ixx = body.inertia_about_com(0);
    out.Iyy = body.inertia_about_com(1);
    out.Izz = body.inertia_about_com(2);
    return out;
  }

  /// tau (and with kPartials dtau/dq, dtau/dqdot and M) summed over the bodies. Per body with
  /// centre of mass c, lever arms r_j = c - o_j, a_j = perp(r_j) = dc/dtheta_j and swing inertia S:
  ///   tau_j += m a_j . (cddot + g e_z) + Iyy phiddot - 1/2 psidot^2 dS/dtheta_j - m y psiddot a_j,x
  ///   tau_0 += S psiddot + Sdot psidot - m y cddot_x
  /// (the Coriolis terms of the off-plane offset y cancel between d/dt dT/dthetadot_j and dT/dtheta_j).
  template <bool kPartials, typename Scalar, typename D2, typename D3>
  void body_by_body(const ChainPose<Scalar>& pose, const Eigen::MatrixBase<D2>& qdot,
                    const Eigen::MatrixBase<D3>& qddot, double payload_mass,
                    InverseDynamicsPartials<Scalar>& out) const {
    const Scalar& swing_rate = qdot(0);
    const Scalar& swing_acceleration = qddot(0);
    // Absolute pitch rates and accelerations of the links (cumulative sums of the joints').
    Vector4<Scalar> link_rate, link_acceleration;
    link_rate(0) = Scalar(0);
    link_acceleration(0) = Scalar(0);
    for (int j = 1; j < 4; ++j) {
      link_rate(j) = link_rate(j - 1) + qdot(j);
      link_acceleration(j) = link_acceleration(j - 1) + qddot(j);
    }
    Vector4<Scalar>& tau = out.tau;
    tau(0) = Scalar(upper_swing_inertia_) * swing_acceleration;
    tau.template tail<3>().setZero();
    if constexpr (kPartials) {
      out.dtau_dq.setZero();
      out.dtau_dqdot.setZero();
      out.M.setZero();
      out.M(0, 0) = Scalar(upper_swing_inertia_);
    }

    for (int b = 0; b < 4; ++b) {
      if (b == 3 && payload_mass == 0.0) continue;
      const PlacedBody<Scalar> body = place(pose, b, payload_mass);
      const double m = body.mass, y = body.y, Ixx = body.Ixx, Iyy = body.Iyy, Izz = body.Izz;
      const int f = body.joint;
      const Scalar &s = body.s, &co = body.co;
      const Vector2<Scalar>& c = body.com;

      // cddot = sum_j a_j qddot_j - sum_j,l r_max(j,l) qdot_j qdot_l; the pairs with
      // max(j, l) = i sum to W_i^2 - W_(i-1)^2, W the link rates.
      std::array<Vector2<Scalar>, 4> r, a;
      Vector2<Scalar> acceleration = Vector2<Scalar>::Zero();
      for (int j = 1; j <= f; ++j) {
        r[j] = c - pose.joint_origin(j);
        a[j] = perp(r[j]);
        acceleration += a[j] * qddot(j) -
                        r[j] * (link_rate(j) * link_rate(j) - link_rate(j - 1) * link_rate(j - 1));
      }
      const Scalar swing_inertia =
          Scalar(m) * (c(0) * c(0) + Scalar(y * y)) + Scalar(Ixx) * s * s + Scalar(Izz) * co * co;
      const Scalar inertia_slope = Scalar(2 * (Ixx - Izz)) * s * co;
      std::array<Scalar, 4> dS;  // dS/dtheta_j
      Scalar swing_inertia_rate = Scalar(0);
      for (int j = 1; j <= f; ++j) {
        dS[j] = Scalar(2 * m) * c(0) * a[j](0) + inertia_slope;
        swing_inertia_rate += dS[j] * qdot(j);
        tau(j) += Scalar(m) * (a[j].dot(acceleration) + Scalar(gravity_) * a[j](1)) +
                  Scalar(Iyy) * link_acceleration(f) - Scalar(0.5) * swing_rate * swing_rate * dS[j] -
                  Scalar(m * y) * swing_acceleration * a[j](0);
      }
      tau(0) += swing_inertia * swing_acceleration + swing_inertia_rate * swing_rate -
                Scalar(m * y) * acceleration(0);

      if constexpr (kPartials) {
        Matrix4<Scalar>& D = out.dtau_dqdot;
        Matrix4<Scalar>& M = out.M;
        M(0, 0) += swing_inertia;
        D(0, 0) += swing_inertia_rate;
        // dcddot/dqdot_k = -2 (r_k W_k + sum_(i>k) r_i qdot_i).
        Vector2<Scalar> tail = Vector2<Scalar>::Zero();
        for (int k = f; k >= 1; --k) {
          const Vector2<Scalar> dacc = Scalar(-2) * (r[k] * link_rate(k) + tail);
          tail += r[k] * qdot(k);
          D(0, k) += swing_rate * dS[k] - Scalar(m * y) * dacc(0);
          D(k, 0) -= swing_rate * dS[k];
          M(0, k) -= Scalar(m * y) * a[k](0);
          for (int j = 1; j <= f; ++j) {
            D(j, k) += Scalar(m) * a[j].dot(dacc);
            if (j <= k) M(j, k) += Scalar(m) * a[j].dot(a[k]) + Scalar(Iyy);
          }
        }
        // d/dtheta_l, with dr_j/dtheta_l = a_max(j,l), da_j/dtheta_l = -r_max(j,l), dc/dtheta_l = a_l
        // and the link angle's sin and cos turning with every l <= f.
        Matrix4<Scalar>& Q = out.dtau_dq;
        const Scalar inertia_curvature = Scalar(2 * (Ixx - Izz)) * (co * co - s * s);
        for (int l = 1; l <= f; ++l) {
          Vector2<Scalar> dacc = Vector2<Scalar>::Zero();
          for (int j = 1; j <= f; ++j) {
            const int h = std::max(j, l);
            dacc -= r[h] * qddot(j) +
                    a[h] * (link_rate(j) * link_rate(j) - link_rate(j - 1) * link_rate(j - 1));
          }
          Scalar dSdot = Scalar(0);  // d(Sdot)/dtheta_l
          for (int j = 1; j <= f; ++j) {
            const int h = std::max(j, l);
            const Scalar ddS = Scalar(2 * m) * (a[l](0) * a[j](0) - c(0) * r[h](0)) + inertia_curvature;
            dSdot += ddS * qdot(j);
            Q(j, l) += Scalar(m) * (a[j].dot(dacc) - r[h].dot(acceleration) - Scalar(gravity_) * r[h](1)) -
                       Scalar(0.5) * swing_rate * swing_rate * ddS + Scalar(m * y) * swing_acceleration * r[h](0);
          }
          Q(0, l) += dS[l] * swing_acceleration + dSdot * swing_rate - Scalar(m * y) * dacc(0);
        }
      }
    }
    if constexpr (kPartials)
      for (int j = 0; j < 4; ++j)
        for (int k = 0; k < j; ++k) out.M(j, k) = out.M(k, j);
  }

  Geometry geometry_;
  double gravity_;
  RigidBody upper_;
  std::array<RigidBody, 4> bodies_;  // boom, arm, bucket, payload (mass given per call)
  double upper_swing_inertia_ = 0.0;
};

}  // namespace excaplan
