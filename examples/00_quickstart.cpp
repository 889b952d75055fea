// Quick start: plan one dig cycle of the deep scenario with the global planner, then drive a
// simulated machine along it with a MotionController (local MPC + momentum observer + FL-PID)
// and report how closely the bucket tip followed the plan. Exits 0 if the RMS is below 5 cm.
// `--deterministic` drops the wall-clock budgets (the MPC and the NLPs run on their iteration
// budgets), for slow or sanitized builds: a solve cut short by the clock tracks worse.
#include <excaplan/excaplan.hpp>
#include <excaplan/io/scenario_json.hpp>

#include <cmath>
#include <cstdio>
#include <cstring>

int main(int argc, char** argv) {
  using namespace excaplan;
  const bool deterministic = argc == 2 && std::strcmp(argv[1], "--deterministic") == 0;
  if (argc > 1 && !deterministic) {
    std::fprintf(stderr, "usage: excaplan_quickstart [--deterministic]\n");
    return 2;
  }
  const Model model;  // the default machine (HX300L class)
  const io::Scenario scenario = io::load_scenario(EXCAPLAN_SOURCE_DIR "/examples/scenarios/deep.json");

  // Global plan: approach, dig, carry to the dump pose (paper section III).
  global::GlobalPlannerOptions planning;
  if (deterministic) planning.dig.solver.max_time = planning.approach.solver.max_time = planning.carry.solver.max_time = HUGE_VAL;
  const global::GlobalPlan plan = global::GlobalPlanner(model, planning).plan(scenario.task, nlp::Backend::ipopt);
  if (!plan.success()) {
    std::fprintf(stderr, "global plan failed: %s\n", plan.message.c_str());
    return 1;
  }

  // The simulated machine (friction, soil, payload) on the scenario's ground, and its controller.
  Plant plant(model, scenario.task.terrain.surface.to_profile(0.0, 12.0, 0.02), PlantOptions{},
              scenario.task.start_q_theta);
  MotionControllerOptions options;
  if (deterministic) options.local.max_time = 0.0;
  MotionController controller(model, options);
  controller.set_reference(plan.trajectory);
  ControllerInput in{plant.time(), plant.q_theta(), plant.qdot_theta(), Eigen::Vector4d::Zero()};
  controller.reset(in);

  // Once per millisecond: measure, update, apply. Score the tip against the global plan.
  const GlobalReference reference(plan.trajectory);
  const int steps = int(std::lround((plan.trajectory.duration() + 1.0) / controller.options().dt));
  ControllerOutput out;
  double square_error = 0.0;
  for (int k = 0; k < steps; ++k) {
    in.t = plant.time();
    in.q_theta = plant.measured_state().head<4>();
    in.qdot_theta = plant.measured_state().tail<4>();
    controller.update(in, out);
    in.u_applied = plant.step(out.u).actuator_force();  // as the cylinder pressures measure it
    const Eigen::Vector4d q_goal = model.joint_angles(reference.evaluate(plant.time()).q);
    const Eigen::Vector3d tip = tip_position_base(model.geometry(), plant.q_theta());
    const Eigen::Vector3d goal = tip_position_base(model.geometry(), q_goal);
    square_error += (tip - goal).squaredNorm();
  }
  const double rms = std::sqrt(square_error / steps);
  std::printf("global plan %.1f s (%.2f m3 planned), tip RMS error %.1f mm over %.1f s, soil in the bucket %.2f m3\n",
              plan.trajectory.duration(), plan.volume, 1e3 * rms, plant.time(), plant.payload_volume());
  return rms < 0.05 ? 0 : 1;
}
