#pragma once
/// @file excavation_volume.hpp
/// @brief The volume terms of the phase-2 cost (eq. (4)): the swept area between the surface
///        and the piecewise-linear tip path (eq. (6), written for non-uniform spacing) with
///        its exact gradient, and the bucket capacity V_cap(θ) (Fig. 4); docs/design.md, eq. (6).

#include "excaplan/common.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/model/machine_parameters.hpp"

#include <type_traits>

namespace excaplan {

namespace detail {

template <typename DX, typename DZ>
inline void check_path_sizes(const Eigen::MatrixBase<DX>& x, const Eigen::MatrixBase<DZ>& z) {
  static_assert(DX::ColsAtCompileTime == 1 && DZ::ColsAtCompileTime == 1,
                "swept_area: x and z must be column vectors");
  static_assert(DX::RowsAtCompileTime == Eigen::Dynamic || DZ::RowsAtCompileTime == Eigen::Dynamic ||
                    DX::RowsAtCompileTime == DZ::RowsAtCompileTime,
                "swept_area: x and z must have the same size");
  static_assert(std::is_same_v<typename DX::Scalar, typename DZ::Scalar>,
                "swept_area: x and z must have the same scalar type");
  eigen_assert(x.size() == z.size() && x.size() >= 2 && "swept_area: need >= 2 equal-sized x, z");
  (void)x;
  (void)z;
}

}  // namespace detail

/// @brief Swept area between the surface and the tip path E_0 … E_n, m² (eq. (6) for free
///        x_k; docs/design.md, eq. (6)):
///        A = ∫_{x_n}^{x_0} z_surf dx − Σ_{k=1}^{n} ½ (z_k + z_{k−1}) (x_{k−1} − x_k).
///        The integral is exact (the antiderivative of the polynomial or of the height
///        field's cubics). For a path under the surface with x decreasing (digging toward the
///        cabin) A is the cut's area; A is smooth in (x, z) everywhere (C² for a polynomial,
///        C¹ with a second derivative jumping at knots for a height field), so no branch
///        depends on the path.
/// @param surface a TerrainCurve, Polynomial or HeightField (value() and integral()).
/// @param x tip x_0 … x_n (n ≥ 1), @param z tip z_0 … z_n, same size and scalar type.
/// Precondition (eigen_assert): x.size() == z.size() ≥ 2.
template <typename Surface, typename DX, typename DZ>
inline typename DX::Scalar swept_area(const Surface& surface, const Eigen::MatrixBase<DX>& x,
                                      const Eigen::MatrixBase<DZ>& z) noexcept {
  using Scalar = typename DX::Scalar;
  detail::check_path_sizes(x, z);
  const Eigen::Index n = x.size() - 1;
  Scalar trapezoids = Scalar(0.5) * (z(1) + z(0)) * (x(0) - x(1));
  for (Eigen::Index k = 2; k <= n; ++k)
    trapezoids += Scalar(0.5) * (z(k) + z(k - 1)) * (x(k - 1) - x(k));
  return surface.integral(Scalar(x(n)), Scalar(x(0))) - trapezoids;
}

/// @brief swept_area() and its exact gradient:
///        ∂A/∂x_j = [j=0] z_surf(x_0) − [j=n] z_surf(x_n) − [j<n] ½(z_j + z_{j+1})
///                  + [j>0] ½(z_{j−1} + z_j),
///        ∂A/∂z_j = −½ ([j>0] (x_{j−1} − x_j) + [j<n] (x_j − x_{j+1})).
/// @param grad_x, grad_z outputs ∂A/∂x and ∂A/∂z, each of the size of x (not resized).
template <typename Surface, typename DX, typename DZ>
inline typename DX::Scalar swept_area_with_gradient(
    const Surface& surface, const Eigen::MatrixBase<DX>& x, const Eigen::MatrixBase<DZ>& z,
    Eigen::Ref<Eigen::Matrix<typename DX::Scalar, Eigen::Dynamic, 1>> grad_x,
    Eigen::Ref<Eigen::Matrix<typename DX::Scalar, Eigen::Dynamic, 1>> grad_z) noexcept {
  using Scalar = typename DX::Scalar;
  detail::check_path_sizes(x, z);
  eigen_assert(grad_x.size() == x.size() && grad_z.size() == z.size());
  const Eigen::Index n = x.size() - 1;
  for (Eigen::Index j = 0; j <= n; ++j) {
    Scalar gx = detail::constant_like(Scalar(x(j)), 0.0);
    Scalar gz = detail::constant_like(Scalar(x(j)), 0.0);
    if (j < n) {
      gx -= Scalar(0.5) * (z(j) + z(j + 1));
      gz -= Scalar(0.5) * (x(j) - x(j + 1));
    }
    if (j > 0) {
      gx += Scalar(0.5) * (z(j - 1) + z(j));
      gz -= Scalar(0.5) * (x(j - 1) - x(j));
    }
    grad_x(j) = gx;
    grad_z(j) = gz;
  }
  grad_x(0) += surface.value(Scalar(x(0)));
  grad_x(n) -= surface.value(Scalar(x(n)));
  return swept_area(surface, x, z);
}

/// @brief Swept volume V_swept = swept_area × bucket width, m³ (docs/design.md, eq. (6)).
template <typename Surface, typename DX, typename DZ>
inline typename DX::Scalar swept_volume(const Surface& surface, const Eigen::MatrixBase<DX>& x,
                                        const Eigen::MatrixBase<DZ>& z,
                                        double bucket_width) noexcept {
  return swept_area(surface, x, z) * typename DX::Scalar(bucket_width);
}

/// @brief Eq. (6) exactly as printed in the paper, which assumes equal spacing:
///        ∫_{x_n}^{x_0} z_surf dx − (z_0 + 2z_1 + … + 2z_{n−1} + z_n)/(2n) · (x_0 − x_n).
///        Equals swept_area() when the x_k are equally spaced; otherwise biased
///        (docs/design.md, eq. (6)). Kept for comparison only.
template <typename Surface, typename DX, typename DZ>
inline typename DX::Scalar swept_area_equal_spacing(const Surface& surface,
                                                    const Eigen::MatrixBase<DX>& x,
                                                    const Eigen::MatrixBase<DZ>& z) noexcept {
  using Scalar = typename DX::Scalar;
  detail::check_path_sizes(x, z);
  const Eigen::Index n = x.size() - 1;
  Scalar sum = z(0) + z(n);
  for (Eigen::Index k = 1; k < n; ++k) sum += Scalar(2) * z(k);
  return surface.integral(Scalar(x(n)), Scalar(x(0))) -
         sum / Scalar(2.0 * double(n)) * (x(0) - x(n));
}

/// @brief The cubic smoothstep s(u) = 3u² − 2u³ for u ∈ [0, 1], 0 below, 1 above (C¹).
template <typename Scalar>
inline Scalar smoothstep(const Scalar& u) noexcept {
  const double v = detail::value_of(u);
  if (v <= 0.0) return detail::constant_like(u, 0.0);  // clamps: flat, so C¹ at the joins
  if (v >= 1.0) return detail::constant_like(u, 1.0);
  return u * u * (Scalar(3) - Scalar(2) * u);
}

/// @brief ds/du = 6u(1 − u) on (0, 1), 0 elsewhere.
template <typename Scalar>
inline Scalar smoothstep_derivative(const Scalar& u) noexcept {
  const double v = detail::value_of(u);
  if (v <= 0.0 || v >= 1.0) return detail::constant_like(u, 0.0);
  return Scalar(6) * u * (Scalar(1) - u);
}

/// @brief Bucket capacity V_cap(θ) = V_max · s((θ − θ_empty)/(θ_full − θ_empty)), m³ (Fig. 4,
///        docs/design.md): 0 up to θ_empty, V_max from θ_full on (θ > π is forbidden by the
///        planner's constraints, not here). Assumes θ_empty < θ_full (validate(MachineParameters)).
template <typename Scalar>
inline Scalar bucket_capacity(const BucketCapacity& c, const Scalar& theta) noexcept {
  const Scalar u = (theta - Scalar(c.theta_empty)) / Scalar(c.theta_full - c.theta_empty);
  return Scalar(c.volume_max) * smoothstep(u);
}

/// @brief dV_cap/dθ = V_max · s'(u) / (θ_full − θ_empty), m³/rad; zero outside
///        (θ_empty, θ_full) and continuous at both ends.
template <typename Scalar>
inline Scalar bucket_capacity_derivative(const BucketCapacity& c, const Scalar& theta) noexcept {
  const double span = c.theta_full - c.theta_empty;
  const Scalar u = (theta - Scalar(c.theta_empty)) / Scalar(span);
  return Scalar(c.volume_max / span) * smoothstep_derivative(u);
}

}  // namespace excaplan
