#pragma once
/// @file scenario_generator.hpp
/// @brief Random dig scenarios for robustness sweeps: from a seed and an
///        index, deterministically, a terrain of degree ≤ 3 (flat, slope, mound, hollow, wave),
///        a dig region within the machine's reach (some at its edge), a target above or below
///        one bucket depth, a soil between loose sand and hard clay, start and dump poses.
///
/// Determinism: every number comes from the generator's own splitmix64 stream, seeded from
/// (seed, index) alone, and is shaped by arithmetic written here (no std:: distributions, whose
/// output differs between standard libraries), so a (seed, index) pair names one scenario on
/// every platform and scenarios of distinct indices are independent (a shard can draw any of
/// them without the others). The distributions are in docs/sweep.md.
///
/// The terrain is the ground of the whole site, not only of the region: the plant samples the
/// surface polynomial over x ∈ [0, 12] m (and its soil force acts at any swing angle), while the
/// planners see it only on [x_min, x_max] and continue it flat beyond. The generator therefore
/// bounds the polynomial where the bucket travels, the corridor from the start and dump tips'
/// radius to x_min and 0.5 m beyond x_max: it may fall away there (air), but not rise more than
/// `site_rise_max` above the nearer end of the region; the start and dump tips keep above it.
/// Start and dump tips lie radially between 1 m before x_min and the region's centre (within
/// 4.5–7.5 m and 5–7 m), which keeps that corridor short.
///
/// The result is plain data in the core (no JSON): excaplan_sweep writes it as a scenario file
/// (docs/design.md, Scenario files) that excaplan_sim --scenario replays.

#include "excaplan/common.hpp"
#include "excaplan/env/polynomial.hpp"
#include "excaplan/env/terrain.hpp"
#include "excaplan/global/global_planner.hpp"
#include "excaplan/model/machine_parameters.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/sim/plant_parameters.hpp"

#include <cstdint>
#include <string>

namespace excaplan {

/// @brief splitmix64 (Steele, Lea & Flood 2014; the seeder of xoshiro): tiny, fast, and the same
///        stream on every platform. Doubles take the top 53 bits.
class SplitMix64 {
 public:
  explicit SplitMix64(std::uint64_t seed) noexcept : state_(seed) {}
  std::uint64_t next() noexcept {
    std::uint64_t z = (state_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  /// Uniform on [0, 1).
  double uniform() noexcept { return double(next() >> 11) * 0x1.0p-53; }
  /// Uniform on [a, b).
  double uniform(double a, double b) noexcept { return a + (b - a) * uniform(); }
  /// True with probability p.
  bool chance(double p) noexcept { return uniform() < p; }
  /// +1 or −1, even odds.
  double sign() noexcept { return chance(0.5) ? 1.0 : -1.0; }

 private:
  std::uint64_t state_;
};

/// @brief Shape of the generated surface on the region (degree ≤ 3 in x).
enum class SurfaceShape { flat, slope, mound, hollow, wave };
/// @brief Shape of the target: `offset` follows the surface at a constant depth, `level` is a
///        flat floor, `graded` an inclined floor.
enum class TargetShape { offset, level, graded };
/// @brief Where the region lies in the reach: well inside, its far end within 0.25 m of the
///        farthest reach at the surface, or its near end at the closest allowed distance.
enum class RegionPlacement { inside, far_edge, near_edge };

const char* to_string(SurfaceShape s) noexcept;
const char* to_string(TargetShape s) noexcept;
const char* to_string(RegionPlacement p) noexcept;

/// @brief Ranges of the generator (docs/sweep.md lists what each draws).
struct ScenarioGeneratorOptions {
  /// The machine (the planners' and the plant's Model). The soil is drawn for each scenario
  /// (GeneratedScenario::plant_parameters).
  MachineParameters machine = hx300l_class();
  double width_min = 1.5, width_max = 5.5;   ///< region length x_max − x_min, m
  double level_min = -1.0, level_max = 1.0;  ///< surface height at the region's centre, m
  double grade_max = 0.3;                    ///< |mean slope| of slope, mound, hollow and wave
  double amplitude_max = 1.2;                ///< |height| of a mound or hollow, m
  double slope_max = 0.6;                    ///< steepest surface in the region (scaled down to it)
  double site_min = 0.0, site_max = 12.0;    ///< where the reach is searched, m
  double site_rise_max = 0.3;                ///< rise in the transfer corridor above the nearer end, m
  double site_drop_max = 6.0;                ///< largest |surface − centre height| in the corridor, m
  double x_near_min = 3.0;                   ///< closest the region comes to the swing axis, m
  /// Target depth as a multiple of the bucket depth (Geometry::bucket_length): half of the
  /// scenarios on [depth_ratio_min, 1), half on [1, depth_ratio_max].
  double depth_ratio_min = 0.15, depth_ratio_max = 2.5;
  /// Soil hardness h: 0 loose sand, 1 hard clay; drawn on [hardness_min, hardness_max].
  double hardness_min = -0.1, hardness_max = 1.1;
  double far_edge_fraction = 0.2, near_edge_fraction = 0.1;  ///< the rest is `inside`
  int passes = 1;
};

/// @brief One generated scenario: what a scenario file holds (io::Scenario's fields) plus what
///        was drawn.
struct GeneratedScenario {
  std::uint64_t seed = 0;
  long index = 0;
  std::string name;         ///< "gen_<seed>_<index>"
  std::string description;  ///< one sentence of what was drawn
  MachineParameters machine;  ///< the options' machine
  /// The plant's data: the drawn soil and the default friction (Friction{}), for
  /// PlantOptions::parameters.
  PlantParameters plant_parameters;
  global::GlobalTask task;    ///< terrain, dig swing, start, dump
  /// The terrain's polynomials, a_0 … a_3 in x (kept for writing the scenario file).
  Eigen::VectorXd surface_coefficients, target_coefficients;
  int passes = 1;
  double dt_plant = 0.001, dt_mpc = 0.02;  ///< defaults (docs/design.md, Scenario files)
  int horizon = 50;

  SurfaceShape surface_shape = SurfaceShape::flat;
  TargetShape target_shape = TargetShape::offset;
  RegionPlacement placement = RegionPlacement::inside;
  double depth = 0.0;        ///< smallest depth of the target below the surface, m
  double depth_ratio = 0.0;  ///< depth / bucket depth
  double relief = 0.0;       ///< max − min of the surface on the region, m
  double max_slope = 0.0;    ///< steepest |dz/dx| of the surface on the region
  double hardness = 0.0;     ///< soil hardness h (ScenarioGeneratorOptions)
  std::string soil_class;    ///< loose_sand, dense_sand, loam, firm_clay, hard_clay (by h)
  int attempts = 1;          ///< draws until the region was within reach
};

/// @brief Is there a bucket orientation θ ∈ [0, π] at which the tip reaches [x, z] (cabin
///        frame) within the strokes?
bool tip_reachable(const Model& model, double x, double z);

/// @brief Largest x ≤ x_hi the tip reaches at height z (1 cm resolution); NaN if none.
double far_reach(const Model& model, double z, double x_hi = 12.0);

/// @brief Smallest x ≥ x_lo the tip reaches at height z (1 cm resolution); NaN if none.
double near_reach(const Model& model, double z, double x_lo = 0.0);

/// @brief p(x − x0) as a polynomial in x: coefficients b of powers of (x − x0) to those of x.
Eigen::VectorXd shift_polynomial(const Eigen::VectorXd& b, double x0);

/// @brief The generator (file comment). generate() is const and safe to call from several
///        threads. Not copyable: the Model it holds refers to its own members.
class ScenarioGenerator {
 public:
  using Options = ScenarioGeneratorOptions;
  /// @throws excaplan::invalid_argument for inconsistent ranges or an invalid machine.
  explicit ScenarioGenerator(std::uint64_t seed, const Options& options = Options{});
  ScenarioGenerator(const ScenarioGenerator&) = delete;
  ScenarioGenerator& operator=(const ScenarioGenerator&) = delete;

  /// @brief Scenario `index` (≥ 0) of this seed. Its terrain passes Terrain::check(), its start
  ///        and dump poses are reachable (the start within the strokes, the dump with θ ≤ π).
  GeneratedScenario generate(long index) const;

  std::uint64_t seed() const noexcept { return seed_; }
  const Options& options() const noexcept { return options_; }
  const Model& model() const noexcept { return model_; }

 private:
  std::uint64_t seed_;
  Options options_;
  Model model_;
};

}  // namespace excaplan

#if EXCAPLAN_HEADER_ONLY
#include "excaplan/sim/scenario_generator.hxx"
#endif
