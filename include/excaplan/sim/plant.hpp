#pragma once
/// @file plant.hpp
/// @brief The plant simulator (PLANT of the paper's Fig. 2): eq. (2), M_theta qddot + h_theta =
///        J_theta^T u + Delta, integrated by RK4 in as many substeps as the stiffness needs, with
///        its own data (PlantOptions::parameters: friction and soil) and what the planners and the
///        observer, which take only a Model, cannot see: friction, the FEE soil force, the payload
///        and the terrain cut, the pumps' limits, stroke end stops, injected disturbances and
///        sensor noise. Settings in plant_options.hpp; the design in docs/plant.md.
///
/// Real-time contract: step() is noexcept and allocates nothing (unless a user callback does);
/// set-up (constructors, reset(), set_terrain()) throws excaplan::invalid_argument on misuse.

#include "excaplan/common.hpp"
#include "excaplan/env/cylinder_friction.hpp"
#include "excaplan/env/excavation_volume.hpp"
#include "excaplan/env/soil.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/sim/plant_options.hpp"
#include "excaplan/sim/pump_limit.hpp"
#include "excaplan/sim/soil_ledger.hpp"

#include <algorithm>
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
  int substeps = 0;               ///< RK4 substeps taken
  bool substeps_capped = false;   ///< the stiffness asked for more than max_substeps
  /// Time of this step during which the pumps could not deliver the demand, for lack of flow
  /// or of power, and the parts at a pump's flow limit and at the power limit, s.
  double flow_limited_time = 0.0, at_flow_max_time = 0.0, at_power_max_time = 0.0;
  /// Mean cylinder-space force the pump limits took from the actuators over the step (N; swing
  /// N·m): u_applied plus this is what the cylinders realised.
  Eigen::Vector4d pump_force = Eigen::Vector4d::Zero();
  /// What the cylinders exerted over the step: the saturated command less what the pumps could
  /// not deliver. A machine's cylinder pressures measure this, and it is the observer's input:
  /// fed the command instead, the observer reads the pumps' cut as a load the actuators cannot
  /// hold, and the MPC stops the joint.
  Eigen::Vector4d actuator_force() const noexcept { return u_applied + pump_force; }
  bool ok() const noexcept { return status == PlantStatus::ok; }
};

/// @brief Running totals of Plant::step() since construction (or reset_counters()).
struct PlantCounters {
  long steps = 0;
  long substeps = 0;         ///< RK4 substeps taken
  int max_substeps = 0;      ///< most substeps in one step
  long capped_steps = 0;     ///< steps whose stiffness asked for more than max_substeps
  double flow_limited_time = 0.0;  ///< s the pumps could not deliver the demand (flow or power)
  double at_flow_max_time = 0.0;   ///< s a pump ran at its flow limit
  double at_power_max_time = 0.0;  ///< s the power limit cut the speeds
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
  Eigen::Vector4d pump = Eigen::Vector4d::Zero();           ///< J_theta^T pump_force (mean over the step)
  Eigen::Vector4d friction_cylinder = Eigen::Vector4d::Zero();  ///< F_fric in cylinder space
  SoilForce soil_force;                                     ///< planar soil force and FEE data
  double payload_mass = 0.0;                                ///< kg, held over the step
};

/// @brief Plant simulator of eq. (2) with the disturbances of docs/design.md, Plant.
class Plant {
 public:
  using Options = PlantOptions;

  /// @brief A plant over flat ground z = 0 (x ∈ [0, 12] m), starting at rest at q0. The
  ///        model gives the rigid bodies, linkage and limits; `options.parameters` the friction
  ///        and the soil.
  /// @throws excaplan::invalid_argument for bad options (validate(options.parameters) among
  ///         them) or a q0 outside the joint range.
  explicit Plant(const Model& model, const Options& options = Options{},
                 const Eigen::Vector4d& q0 = default_pose());

  /// @brief A plant over the given terrain profile (it keeps its own copy), at rest at q0.
  /// @param model must outlive the plant
  Plant(const Model& model, HeightProfile terrain, const Options& options = Options{},
        const Eigen::Vector4d& q0 = default_pose());

  /// @brief The scenario start pose (docs/design.md, Scenarios) with the swing at 0: tip at x 6.0, z 2.0.
  static Eigen::Vector4d default_pose() {
    return Eigen::Vector4d(0.0, -43.6 * M_PI / 180.0, 120.1 * M_PI / 180.0, -7.7 * M_PI / 180.0);
  }

  /// @brief Restarts at (q0, qdot0) at time t0; keeps the terrain and the payload.
  /// @throws excaplan::invalid_argument if q0, qdot0 are not finite or q0 leaves the joint range.
  void reset(const Eigen::Vector4d& q0, const Eigen::Vector4d& qdot0 = Eigen::Vector4d::Zero(), double t0 = 0.0);

  /// @brief Replaces the terrain (both the committed surface and the cut surface).
  void set_terrain(HeightProfile terrain);

  /// @brief Sets the soil volume in the bucket (m³, ≥ 0; capped by V_cap(theta)). A set-up call
  ///        outside the soil ledger: the soil comes from, or goes to, nowhere.
  void set_payload_volume(double volume);

  /// @brief Empties the bucket (the caller dumps it outside the profile) and returns the
  ///        volume, m³; counted in soil_ledger().dumped.
  double dump_payload() noexcept;

  /// @brief One step of eq. (2) with the default dt.
  PlantStepResult step(const Eigen::Vector4d& u) noexcept { return step(u, options_.dt); }

  /// @brief One step of eq. (2) over dt (RK4 substeps, docs/plant.md) with u saturated at
  ///        limits.force_min/max and held constant (zero-order hold). Rejects NaN u or a bad dt
  ///        with a status, leaving the state unchanged.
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

  /// @brief Soil in the bucket V_p (≤ V_cap(theta) out of the soil, ≤ V_max in it), m³, and its
  ///        mass, kg.
  double payload_volume() const noexcept { return payload_volume_; }
  /// @brief The part the bucket carries, min(V_p, V_cap(theta)), m³, and its mass, kg: what
  ///        enters the dynamics and the surcharge (in the soil the rest is held by the ground).
  double carried_volume() const noexcept { return std::min(payload_volume_, capacity()); }
  double payload_mass() const noexcept { return model_->payload_mass(carried_volume()); }
  /// @brief Where the soil went since construction: cut, spilled, dumped (soil_ledger.hpp).
  const SoilLedger& soil_ledger() const noexcept { return ledger_; }
  /// @brief Soil cut from the profile by the tip, m³ (cumulative).
  double removed_volume() const noexcept { return ledger_.removed; }
  /// @brief Soil spilled from the bucket, m³ (cumulative; onto the profile and off it).
  double spilled_volume() const noexcept { return ledger_.spilled + ledger_.spilled_off_profile; }
  /// @brief Substep and pump-limit totals.
  const PlantCounters& counters() const noexcept { return counters_; }
  void reset_counters() noexcept { counters_ = PlantCounters{}; }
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
  const PumpLimit& pump_limit() const noexcept { return pump_; }

 private:
  // What the first RK4 stage knows that the substep count needs.
  struct StageInfo {
    Eigen::Matrix4d M_inv = Eigen::Matrix4d::Zero();
    Eigen::Vector4d dL = Eigen::Vector4d::Zero();      // diagonal of J_theta
    Eigen::Vector4d qdot_L = Eigen::Vector4d::Zero();
    Eigen::Vector4d stop_damping = Eigen::Vector4d::Zero();  // end-stop damper in contact, N/(m/s)
    Eigen::Matrix<double, 2, 4> J_tip = Eigen::Matrix<double, 2, 4>::Zero();
    SoilForce soil;
  };

  // C¹ spring of the end stop: force and potential for a penetration p.
  double stop_force(double p) const noexcept;
  double stop_energy(double p) const noexcept;

  // End-stop force in cylinder space (acts on q_L, positive extends).
  // `damping` (if given) receives the damper coefficient of each stop in contact.
  Eigen::Vector4d end_stop_force(const Eigen::Vector4d& L, const Eigen::Vector4d& Ldot, const Eigen::Matrix4d& M,
                                 const Eigen::Vector4d& dL, Eigen::Vector4d* damping = nullptr) const noexcept;

  // Right-hand side f_theta(x, u, Delta) of eq. (2); fills `log` with Delta's parts and `info`
  // with the stiffness data if given.
  Vector8d rhs(const Vector8d& x, const Eigen::Vector4d& u, double t, double payload_mass, DisturbanceLog* log,
               StageInfo* info) const noexcept;

  // The stiffness estimate lambda (1/s) of a step of length dt from its first stage.
  double stiffness(const StageInfo& info, const Vector8d& xdot, const Eigen::Vector4d& u, double dt) const noexcept;

  // Shares the speeds of x among the pumps (PumpLimit) by impulses on the limited cylinders;
  // adds the impulse (cylinder space, N·s) and the limited time to the step's result.
  void limit_speeds(Vector8d& x, const Eigen::Vector4d& u, double payload_mass, double h, PlantStepResult& r,
                    Eigen::Vector4d& impulse) const noexcept;

  double surface_depth(const Eigen::Vector2d& tip) const noexcept { return terrain_.height(tip(0)) - tip(1); }

  // Spills what exceeds V_cap(theta) ahead of the tip (or off the profile).
  void spill_excess() noexcept;

  // Cut, payload and spill bookkeeping after a step.
  void update_terrain() noexcept;

  void sample_measurement() noexcept;

  const Model* model_;
  Options options_;
  CylinderFriction friction_;
  SoilModel soil_;
  PumpLimit pump_;
  HeightProfile terrain_;
  HeightProfile cut_;
  Vector8d x_ = Vector8d::Zero();
  Vector8d measured_ = Vector8d::Zero();
  double time_ = 0.0;
  Eigen::Vector2d tip_ = Eigen::Vector2d::Zero();
  bool digging_ = false;
  double payload_volume_ = 0.0;
  SoilLedger ledger_;
  PlantCounters counters_;
  DisturbanceLog log_;
  PlantStepResult last_;
  std::mt19937 rng_;
  std::normal_distribution<double> normal_{0.0, 1.0};
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/plant.hxx"
#endif
