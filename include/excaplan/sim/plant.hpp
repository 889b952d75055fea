#pragma once
/// @file plant.hpp
/// @brief The plant simulator (PLANT of the paper's Fig. 2): the joint-space dynamics eq. (2),
///        M_theta qddot + h_theta = J_theta^T u + Delta, integrated by classical RK4 (1 ms by
///        default), with the disturbances of SPEC §4 that the planners and the observer never
///        see: cylinder friction, the FEE soil force, the payload of gathered soil and the terrain
///        cut, plus optional injected disturbances and sensor noise for tests.
///
/// What Delta contains. The logged true disturbance is every generalized joint force that is not
/// J_theta^T u: friction J_theta^T F_fric + soil J_E^T F_soil + the injected Delta_ext + the
/// stroke end-stop force J_theta^T F_stop. It is evaluated at the state at the START of the
/// step (the first RK4 stage), so that M(q_k) qddot_k + h(q_k, qdot_k) − J_theta(q_k)^T u_k =
/// Delta_k holds at the logged samples. Inside a step every RK4 stage re-evaluates friction,
/// soil, end stops and Delta_ext (at the stage time); the payload mass and the terrain are held
/// for the step. The payload is part of the plant's rigid-body model (its mass enters M, C, G),
/// not of Delta: an observer that runs the nominal model (payload 0) sees its weight and inertia
/// in Delta_hat on top of the logged Delta.
///
/// Stroke end stops. Beyond a stroke limit (and the swing limits) a stiff spring-damper acts in
/// cylinder space: spring force s(p) = k p²/(2 delta_s) for a penetration 0 ≤ p ≤ delta_s and
/// k (p − delta_s/2) beyond (C¹ onset, so RK4 keeps its order through contact), plus a damper
/// c = 2 zeta sqrt(k m_eff) with m_eff = M_jj / (dL_j/dtheta_j)², faded in with min(p/delta_s, 1)
/// and never pulling. Defaults (k = 1e8 N/m or N·m/rad, zeta = 0.7, delta_s = 1 mm) hold the
/// largest cylinder force with ≈ 5 mm of overtravel and keep RK4 at 1 ms well inside its
/// stability region. With zeta = 0 the stop is conservative and its potential is part of
/// energy().
///
/// Terrain and payload (SPEC §4). The plant owns two height profiles: `terrain()`, the surface
/// the soil force sees (the surface as it was when the current dig started), and `cut_surface()`,
/// which every step lowers to min(surface, tip path) along the tip's segment. A dig starts when
/// the tip goes below `terrain()` and ends when it comes back above; the end commits the cut,
/// terrain() ← cut_surface(). The area each step removes from cut_surface(), times the bucket
/// width, adds to the gathered soil volume V_g. The payload in the bucket is
/// V_p = min(V_g, V_cap(theta)) (excavation_volume.hpp); while the tip is out of the soil the
/// excess spills for good, V_g ← min(V_g, V_cap(theta)) (so opening the bucket dumps it). Its
/// mass rho_payload V_p enters the dynamics through `payload_mass`.
///
/// Stiffness guard. The tanh-smoothed friction and the speed-smoothed soil force are very steep
/// at rest (friction (F_s + mu_L |u|)/eps reaches 1e7 N/(m/s) on the bucket cylinder at full
/// force; the soil P/eps_v ≈ 1.5e6 N/(m/s) at 1 m depth), far beyond what explicit RK4 at 1 ms
/// can integrate through a ≈ 350 kg effective tip mass. Each stage therefore widens a smoothing
/// velocity where (and only where) needed, eps ← max(eps, slope_level · m_eff^{-1} · dt / g),
/// with m_eff^{-1} = (M^-1)_jj / J_j² per cylinder and the largest eigenvalue of
/// J_xz M^-1 J_xz^T at the tip, g = `stiffness_guard` (default 1 against RK4's 2.78).
///
/// Real-time contract: step() is noexcept and allocates nothing (unless a user callback does);
/// set-up (constructors, reset(), set_terrain()) throws excaplan::invalid_argument on misuse.
///
/// The settings (PlantOptions, EndStopOptions, SensorNoise, ExternalDisturbance) are in
/// plant_options.hpp, included here.

#include "excaplan/common.hpp"
#include "excaplan/env/cylinder_friction.hpp"
#include "excaplan/env/excavation_volume.hpp"
#include "excaplan/env/soil.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/sim/plant_options.hpp"

#include <array>
#include <cmath>
#include <ostream>
#include <random>

namespace excaplan {

using Vector8d = Eigen::Matrix<double, 8, 1>;

/// @brief Outcome of Plant::step().
enum class PlantStatus {
  ok,
  not_finite_input,   ///< u was NaN or infinite: nothing applied, state unchanged
  invalid_time_step,  ///< dt not finite or not positive: state unchanged
  numerical_failure,  ///< the integrated state was not finite: state unchanged
};

inline const char* to_string(PlantStatus s) {
  switch (s) {
    case PlantStatus::ok: return "ok";
    case PlantStatus::not_finite_input: return "not_finite_input";
    case PlantStatus::invalid_time_step: return "invalid_time_step";
    case PlantStatus::numerical_failure: return "numerical_failure";
  }
  return "unknown";
}
inline std::ostream& operator<<(std::ostream& os, PlantStatus s) { return os << to_string(s); }

/// @brief What Plant::step() did.
struct PlantStepResult {
  PlantStatus status = PlantStatus::ok;
  Eigen::Vector4d u_applied = Eigen::Vector4d::Zero();  ///< u after saturation at the force limits
  std::array<bool, 4> saturated_axes{{false, false, false, false}};
  bool saturated = false;  ///< any axis saturated
  bool ok() const noexcept { return status == PlantStatus::ok; }
};

/// @brief The true disturbance of the last step, evaluated at the state at its start. For
///        logging and tests only: planners and the observer must never read it.
struct DisturbanceLog {
  double time = 0.0;                                        ///< start of the step, s
  Eigen::Vector4d total = Eigen::Vector4d::Zero();          ///< Delta, joint space
  Eigen::Vector4d friction = Eigen::Vector4d::Zero();       ///< J_theta^T F_fric
  Eigen::Vector4d soil = Eigen::Vector4d::Zero();           ///< J_E^T F_soil
  Eigen::Vector4d external = Eigen::Vector4d::Zero();       ///< Delta_ext
  Eigen::Vector4d end_stop = Eigen::Vector4d::Zero();       ///< J_theta^T F_stop
  Eigen::Vector4d friction_cylinder = Eigen::Vector4d::Zero();  ///< F_fric in cylinder space
  SoilForce soil_force;                                     ///< planar soil force and FEE data
  double payload_mass = 0.0;                                ///< kg, held over the step
};

/// @brief Plant simulator of eq. (2) with the disturbances of SPEC §4.
class Plant {
 public:
  using Options = PlantOptions;

  /// @brief A plant over flat ground z = 0 (x ∈ [0, 12] m), starting at rest at q0.
  /// @throws excaplan::invalid_argument for bad options or a q0 outside the joint range.
  explicit Plant(const Model& model, const Options& options = Options{},
                 const Eigen::Vector4d& q0 = default_pose());

  /// @brief A plant over the given terrain profile (it keeps its own copy), at rest at q0.
  /// @param model must outlive the plant
  Plant(const Model& model, HeightProfile terrain, const Options& options = Options{},
        const Eigen::Vector4d& q0 = default_pose());

  /// @brief The scenario start pose of SPEC §8 with the swing at 0: tip at x 6.0, z 2.0.
  static Eigen::Vector4d default_pose() {
    return Eigen::Vector4d(0.0, -43.6 * M_PI / 180.0, 120.1 * M_PI / 180.0, -7.7 * M_PI / 180.0);
  }

  /// @brief Restarts at (q0, qdot0) at time t0; keeps the terrain and the payload.
  /// @throws excaplan::invalid_argument if q0, qdot0 are not finite or q0 leaves the joint range.
  void reset(const Eigen::Vector4d& q0, const Eigen::Vector4d& qdot0 = Eigen::Vector4d::Zero(), double t0 = 0.0);

  /// @brief Replaces the terrain (both the committed surface and the cut surface).
  void set_terrain(HeightProfile terrain);

  /// @brief Sets the soil volume in the bucket (m³, ≥ 0; still capped by V_cap(theta)).
  void set_payload_volume(double volume);

  /// @brief One step of eq. (2) with the default dt.
  PlantStepResult step(const Eigen::Vector4d& u) noexcept { return step(u, options_.dt); }

  /// @brief One RK4 step of eq. (2) over dt with u saturated at limits.force_min/max and held
  ///        constant (zero-order hold). Rejects NaN u or a bad dt with a status, leaving the
  ///        state unchanged.
  PlantStepResult step(const Eigen::Vector4d& u, double dt) noexcept;

  /// @brief The true state x_theta = [q_theta; qdot_theta].
  const Vector8d& state() const noexcept { return x_; }
  Eigen::Vector4d q_theta() const noexcept { return x_.head<4>(); }
  Eigen::Vector4d qdot_theta() const noexcept { return x_.tail<4>(); }
  /// @brief The measured state: the true state plus the sensor noise drawn after the last step.
  const Vector8d& measured_state() const noexcept { return measured_; }
  double time() const noexcept { return time_; }
  /// @brief The result of the last step() call.
  const PlantStepResult& last_step() const noexcept { return last_; }
  /// @brief The true disturbance of the last step (at its start state). Logging only.
  const DisturbanceLog& true_disturbance() const noexcept { return log_; }

  /// @brief The true Delta and its parts at any state (same evaluation as inside step(), with
  ///        the current terrain and payload); for tests.
  DisturbanceLog disturbance_at(const Eigen::Vector4d& q, const Eigen::Vector4d& qdot, const Eigen::Vector4d& u,
                                double t) const noexcept;

  /// @brief Soil in the bucket V_p = min(V_g, V_cap(theta)), m³, and its mass, kg.
  double payload_volume() const noexcept { return payload_volume_; }
  double payload_mass() const noexcept { return model_->payload_mass(payload_volume_); }
  /// @brief Soil gathered since the bucket was last emptied, V_g, m³ (may exceed V_cap while digging).
  double gathered_volume() const noexcept { return gathered_; }
  /// @brief V_cap(theta) at the current state, m³.
  double capacity() const noexcept;
  /// @brief True while the tip is below terrain().
  bool digging() const noexcept { return digging_; }
  /// @brief The surface the soil force sees (committed after each dig).
  const HeightProfile& terrain() const noexcept { return terrain_; }
  /// @brief The surface cut by the tip path so far (committed into terrain() when a dig ends).
  const HeightProfile& cut_surface() const noexcept { return cut_; }
  /// @brief Commits the cut now (terrain() ← cut_surface()).
  void commit_cut() noexcept {
    if (options_.terrain_cut) terrain_ = cut_;
  }

  /// @brief Tip pose E = [x, z, theta] in F_C.
  Eigen::Vector3d tip_pose() const noexcept;

  /// @brief T + V + the end stops' spring energy, J (conserved by the passive plant at u = 0).
  double energy() const noexcept;

  const Model& model() const noexcept { return *model_; }
  const Options& options() const noexcept { return options_; }
  const CylinderFriction& friction_model() const noexcept { return friction_; }
  const SoilModel& soil_model() const noexcept { return soil_; }

 private:
  static MachineParameters soil_machine(const Model& model, const Options& options);

  // C¹ spring of the end stop: force and potential for a penetration p.
  double stop_force(double p) const noexcept;
  double stop_energy(double p) const noexcept;

  // End-stop force in cylinder space (acts on q_L, positive extends).
  Eigen::Vector4d end_stop_force(const Eigen::Vector4d& L, const Eigen::Vector4d& Ldot, const Eigen::Matrix4d& M,
                                 const Eigen::Vector4d& dL) const noexcept;

  // Right-hand side f_theta(x, u, Delta) of eq. (2); fills `log` with Delta's parts if given.
  Vector8d rhs(const Vector8d& x, const Eigen::Vector4d& u, double t, double payload_mass, double dt,
               DisturbanceLog* log) const noexcept;

  double surface_depth(const Eigen::Vector2d& tip) const noexcept { return terrain_.height(tip(0)) - tip(1); }

  void update_payload_cap() noexcept;

  // Cut bookkeeping after a step (SPEC §4).
  void update_terrain() noexcept;

  void sample_measurement() noexcept;

  const Model* model_;
  Options options_;
  CylinderFriction friction_;
  SoilModel soil_;
  HeightProfile terrain_;
  HeightProfile cut_;
  Vector8d x_ = Vector8d::Zero();
  Vector8d measured_ = Vector8d::Zero();
  double time_ = 0.0;
  Eigen::Vector2d tip_ = Eigen::Vector2d::Zero();
  bool digging_ = false;
  double gathered_ = 0.0;
  double payload_volume_ = 0.0;
  DisturbanceLog log_;
  PlantStepResult last_;
  std::mt19937 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/plant.hxx"
#endif
