// The scenario generator of the robustness sweep: a (seed, index) pair names
// one scenario (the same numbers on every call, independent of other indices), distinct indices
// give distinct scenarios, every terrain passes Terrain::check(), every drawn quantity lies in its
// stated range, and the poses are reachable.
#include <excaplan/model/model.hpp>
#include <excaplan/sim/scenario_generator.hpp>

#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <set>
#include <string>

using namespace excaplan;

namespace {

bool same(const GeneratedScenario& a, const GeneratedScenario& b) {
  return a.surface_coefficients == b.surface_coefficients && a.target_coefficients == b.target_coefficients &&
         a.task.terrain.x_min == b.task.terrain.x_min && a.task.terrain.x_max == b.task.terrain.x_max &&
         a.task.start_q_theta == b.task.start_q_theta && a.task.dump_tip == b.task.dump_tip &&
         a.task.swing_dig == b.task.swing_dig && a.task.dump_swing == b.task.dump_swing &&
         a.plant_parameters.soil.cohesion == b.plant_parameters.soil.cohesion &&
         a.plant_parameters.soil.density == b.plant_parameters.soil.density &&
         a.description == b.description;
}

}  // namespace

TEST_CASE("splitmix64 reproduces the reference stream", "[scenario_generator]") {
  // First outputs of splitmix64 seeded with 1234567 (the reference implementation's test vector).
  SplitMix64 r(1234567);
  CHECK(r.next() == 6457827717110365317ull);
  CHECK(r.next() == 3203168211198807973ull);
  CHECK(r.next() == 9817491932198370423ull);
  for (int i = 0; i < 1000; ++i) {
    const double u = r.uniform();
    REQUIRE((u >= 0.0 && u < 1.0));
  }
}

TEST_CASE("a seed and an index name one scenario", "[scenario_generator]") {
  const ScenarioGenerator a(42), b(42), c(43);
  for (long i : {0L, 1L, 7L, 199L}) {
    const GeneratedScenario x = a.generate(i);
    CHECK(same(x, a.generate(i)));  // repeatable
    CHECK(same(x, b.generate(i)));  // independent of the generator object and of earlier calls
    CHECK_FALSE(same(x, c.generate(i)));
    CHECK(x.index == i);
    CHECK(x.seed == 42u);
    CHECK(x.name == "gen_42_" + std::to_string(i));
  }
  // Drawing index 5 alone (as a shard does) gives what a full run gives.
  const ScenarioGenerator fresh(42);
  CHECK(same(fresh.generate(5), a.generate(5)));
}

TEST_CASE("generated scenarios are valid, in range and distinct", "[scenario_generator]") {
  const ScenarioGenerator gen(7);
  const ScenarioGeneratorOptions& o = gen.options();
  const Model& model = gen.model();
  const double deg = M_PI / 180.0;
  std::set<std::string> descriptions;
  std::set<SurfaceShape> surfaces;
  std::set<TargetShape> targets;
  std::set<RegionPlacement> placements;
  int deep = 0, shallow = 0;
  constexpr int kCount = 120;
  for (long i = 0; i < kCount; ++i) {
    const GeneratedScenario g = gen.generate(i);
    INFO("index " << i << ": " << g.description);
    const Terrain& t = g.task.terrain;
    REQUIRE_NOTHROW(t.check());
    REQUIRE_NOTHROW(validate(g.machine));
    REQUIRE_NOTHROW(validate(g.plant_parameters));
    descriptions.insert(g.description);
    surfaces.insert(g.surface_shape);
    targets.insert(g.target_shape);
    placements.insert(g.placement);

    // Terrain: degree ≤ 3, the region within the site and the allowed reach, the surface on the
    // region reachable, not steeper than slope_max, the target below it by the drawn depth.
    CHECK(g.surface_coefficients.size() <= 4);
    CHECK(g.target_coefficients.size() <= 4);
    CHECK(t.x_min >= o.x_near_min - 1e-9);
    CHECK(t.x_max <= o.site_max);
    CHECK(t.x_max - t.x_min >= o.width_min - 1e-9);
    CHECK(t.x_max - t.x_min <= o.width_max + 1e-9);
    CHECK(g.max_slope <= o.slope_max + 1e-6);
    CHECK(g.depth_ratio >= o.depth_ratio_min);
    CHECK(g.depth_ratio <= o.depth_ratio_max);
    CHECK(g.depth == Approx(g.depth_ratio * o.machine.geometry.bucket_length).margin(1e-4));
    CHECK(g.depth > 0.1);
    const Polynomial surface(g.surface_coefficients), target(g.target_coefficients);
    for (int k = 0; k <= 20; ++k) {
      const double x = t.x_min + (t.x_max - t.x_min) * k / 20.0;
      CHECK(tip_reachable(model, x, surface.value(x)));
      CHECK(surface.value(x) - target.value(x) >= g.depth - 1e-4);
      CHECK(surface.value(x) == Approx(t.surface_height(x)).margin(1e-12));
    }
    if (g.placement == RegionPlacement::far_edge) CHECK(far_reach(model, surface.value(t.x_max)) - t.x_max <= 0.25 + 0.02);
    // In the transfer corridor (from the start and dump tips' radius to x_min, and 0.5 m beyond
    // x_max) no rise beyond site_rise_max above the nearer end of the region.
    const double corridor = std::min({model.tip_pose(g.task.start_q_theta)(0), g.task.dump_tip(0), t.x_min}) - 0.5;
    for (double x = corridor; x <= t.x_max + 0.5; x += 0.05) {
      if (x < t.x_min) CHECK(surface.value(x) <= surface.value(t.x_min) + o.site_rise_max + 1e-3);
      if (x > t.x_max) CHECK(surface.value(x) <= surface.value(t.x_max) + o.site_rise_max + 1e-3);
    }

    // Soil inside the hardness line's ranges.
    const Soil& s = g.plant_parameters.soil;
    CHECK(g.hardness >= o.hardness_min);
    CHECK(g.hardness <= o.hardness_max);
    CHECK(s.density >= 1500.0 + 550.0 * o.hardness_min - 50.0);
    CHECK(s.density <= 1500.0 + 550.0 * o.hardness_max + 50.0);
    CHECK(s.cohesion >= 0.8 * 500.0 * std::pow(160.0, o.hardness_min));
    CHECK(s.cohesion <= 1.25 * 500.0 * std::pow(160.0, o.hardness_max));
    CHECK(s.friction_angle >= 0.0);
    CHECK(s.friction_angle <= 45.0 * deg);
    CHECK(s.tool_friction_angle <= s.friction_angle);
    CHECK(s.adhesion <= 0.5 * s.cohesion + 1e-9);

    // Poses: the start within the strokes and above the ground, the dump reachable with θ ≤ π.
    const Limits& lim = g.machine.limits;
    CHECK(model.linkage().check_angles(g.task.start_q_theta) == LinkageStatus::ok);
    const Eigen::Vector3d start_tip = model.tip_pose(g.task.start_q_theta);
    CHECK(start_tip(1) >= surface.value(start_tip(0)) + 0.8 - 1e-6);
    CHECK(model.inverse_kinematics(g.task.dump_tip, g.task.dump_swing).ok());
    CHECK(g.task.dump_tip(2) <= M_PI);
    for (double psi : {g.task.swing_dig, g.task.start_q_theta(0), g.task.dump_swing}) {
      CHECK(psi >= lim.swing_angle_min);
      CHECK(psi <= lim.swing_angle_max);
    }
    CHECK(g.attempts <= 40);
    (g.depth_ratio < 1.0 ? shallow : deep) += 1;
  }
  CHECK(descriptions.size() == std::size_t(kCount));
  CHECK(surfaces.size() == 5);
  CHECK(targets.size() == 3);
  CHECK(placements.size() == 3);
  CHECK(shallow > kCount / 4);
  CHECK(deep > kCount / 4);
}

TEST_CASE("shift_polynomial expands powers of (x - x0)", "[scenario_generator]") {
  const Eigen::Vector4d b(1.0, -2.0, 0.5, 0.25);
  const Polynomial p(shift_polynomial(b, 3.0));
  for (double x : {-1.0, 0.0, 2.5, 7.0}) {
    const double t = x - 3.0;
    CHECK(p.value(x) == Approx(1.0 - 2.0 * t + 0.5 * t * t + 0.25 * t * t * t).epsilon(1e-12));
  }
}

TEST_CASE("inconsistent generator ranges are rejected", "[scenario_generator]") {
  ScenarioGeneratorOptions o;
  o.width_min = 6.0;
  o.width_max = 2.0;
  CHECK_THROWS_AS(ScenarioGenerator(1, o), excaplan::invalid_argument);
  CHECK_THROWS_AS(ScenarioGenerator(1).generate(-1), excaplan::invalid_argument);
}
