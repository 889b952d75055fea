#pragma once
/// @file excaplan.hpp
/// @brief Umbrella header of the Eigen-only core: model, terrain and soil, trajectories, the
///        planners' problems, AL-DDP, MPC, observer, controller, plant and closed loop. The
///        optional parts have headers of their own: excaplan/ipopt.hpp, excaplan/nlopt.hpp
///        (NLP back ends) and excaplan/json.hpp (machine and scenario files).

#include "excaplan/common.hpp"

#include "excaplan/model/model.hpp"
#include "excaplan/model/pump_flow.hpp"

#include "excaplan/env/cylinder_friction.hpp"
#include "excaplan/env/excavation_volume.hpp"
#include "excaplan/env/height_field.hpp"
#include "excaplan/env/height_profile.hpp"
#include "excaplan/env/soil.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/env/terrain_curve.hpp"

#include "excaplan/trajectory/bernstein.hpp"
#include "excaplan/trajectory/global_trajectory.hpp"
#include "excaplan/trajectory/waypoint_timing.hpp"

#include "excaplan/nlp/check.hpp"
#include "excaplan/nlp/problem.hpp"
#include "excaplan/nlp/solve.hpp"

#include "excaplan/global/backends.hpp"
#include "excaplan/global/global_planner.hpp"

#include "excaplan/solver/al_ddp.hpp"

#include "excaplan/local/global_reference.hpp"
#include "excaplan/local/local_planner.hpp"

#include "excaplan/estimation/momentum_observer.hpp"
#include "excaplan/control/feedback_linearizing_pid.hpp"
#include "excaplan/control/motion_controller.hpp"
#include "excaplan/control/reference_interpolator.hpp"

#include "excaplan/sim/closed_loop.hpp"
#include "excaplan/sim/excavation.hpp"
#include "excaplan/sim/excavation_goal.hpp"
#include "excaplan/sim/layer_depth.hpp"
#include "excaplan/sim/pass_planner.hpp"
#include "excaplan/sim/plant.hpp"
#include "excaplan/sim/plant_parameters.hpp"
#include "excaplan/sim/pump_limit.hpp"
#include "excaplan/sim/scenario_generator.hpp"
