#pragma once
/// @file scenario_json.hxx
/// @brief Definitions of scenario_json.hpp and of scenario_from_json() of json_value.hpp
///        (included by scenario_json.hpp in header-only mode; compiled by
///        src/io/scenario_json.cpp into excaplan::compiled otherwise).
#include "excaplan/io/scenario_json.hpp"

#include "excaplan/env/terrain.hpp"
#include "excaplan/io/json.hpp"
#include "excaplan/io/json_value.hpp"
#include "excaplan/io/machine_json.hpp"
#include "excaplan/model/linkage.hpp"
#include "excaplan/model/model.hpp"

#include <array>
#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

namespace excaplan::io {

namespace detail {

EXCAPLAN_INLINE std::string parent_directory(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  return slash == std::string::npos ? std::string() : path.substr(0, slash + 1);
}

EXCAPLAN_INLINE std::string file_stem(const std::string& path) {
  const std::size_t slash = path.find_last_of('/');
  std::string base = slash == std::string::npos ? path : path.substr(slash + 1);
  const std::size_t dot = base.find_last_of('.');
  return dot == std::string::npos || dot == 0 ? base : base.substr(0, dot);
}

// An integer in [1, max]; the message names the key and the bound.
EXCAPLAN_INLINE int positive_integer(const JsonReader& r, const std::string& key, int max) {
  const double v = r.number(key);
  if (!(v >= 1.0 && std::floor(v) == v))
    excaplan::detail::raise("key '" + r.key_path(key) + "' must be a positive integer");
  if (v > double(max))
    excaplan::detail::raise("key '" + r.key_path(key) + "' = " + excaplan::detail::format_number(v) +
                            " is above its bound " + std::to_string(max));
  return int(v);
}

// A number in [lo, hi] (finite by JsonReader::number); the message names the key and the range.
EXCAPLAN_INLINE double bounded_number(const JsonReader& r, const std::string& key, double lo, double hi,
                                      const char* unit) {
  const double v = r.number(key);
  if (!(v >= lo && v <= hi))
    excaplan::detail::raise("key '" + r.key_path(key) + "' = " + excaplan::detail::format_number(v) + " " + unit +
                            " is outside [" + excaplan::detail::format_number(lo) + ", " +
                            excaplan::detail::format_number(hi) + "] " + unit);
  return v;
}

EXCAPLAN_INLINE Eigen::VectorXd coefficients(const JsonReader& r, const std::string& key) {
  const Eigen::VectorXd c = r.vector(key);
  if (c.size() == 0)
    excaplan::detail::raise("key '" + r.key_path(key) + "' must list at least one coefficient (a0)");
  if (c.size() > 21)
    excaplan::detail::raise("key '" + r.key_path(key) + "' has more than 21 coefficients (degree > 20)");
  return c;
}

// One field of a CSV line as a number; false unless the whole field is one.
EXCAPLAN_INLINE bool parse_number(std::string field, double& out) {
  const std::size_t b = field.find_first_not_of(" \t");
  const std::size_t e = field.find_last_not_of(" \t");
  if (b == std::string::npos) return false;
  field = field.substr(b, e - b + 1);
  char* end = nullptr;
  errno = 0;
  out = std::strtod(field.c_str(), &end);
  return end == field.c_str() + field.size() && errno != ERANGE;
}

// Checks that sampled points of a terrain curve are enough and cover the region; `label`
// starts the message ("key 'terrain.surface.points'").
EXCAPLAN_INLINE void check_coverage(const std::vector<std::array<double, 2>>& pts, const std::string& label,
                                    double x_min, double x_max) {
  if (pts.size() < 2)
    excaplan::detail::raise(label + " needs at least two points (got " + std::to_string(pts.size()) + ")");
  if (pts.front()[0] > x_min || pts.back()[0] < x_max)
    excaplan::detail::raise(label + ": the points span x in [" +
                            excaplan::detail::format_number(pts.front()[0]) + ", " +
                            excaplan::detail::format_number(pts.back()[0]) + "], which does not cover [x_min, x_max] = [" +
                            excaplan::detail::format_number(x_min) + ", " + excaplan::detail::format_number(x_max) +
                            "]");
}

// Points x,z from a CSV file: two numeric columns separated by a comma, semicolon, tab or
// spaces; an optional header line first; blank lines and lines starting with '#' skipped.
EXCAPLAN_INLINE std::vector<std::array<double, 2>> read_csv_points(const std::string& file, const std::string& key) {
  std::ifstream in(file);
  if (!in) excaplan::detail::raise("key '" + key + "': cannot open '" + file + "'");
  std::vector<std::array<double, 2>> pts;
  std::string line;
  bool first = true;
  for (int number = 1; std::getline(in, line); ++number) {
    if (!line.empty() && line.back() == '\r') line.pop_back();
    const std::size_t b = line.find_first_not_of(" \t");
    if (b == std::string::npos || line[b] == '#') continue;
    const char* separators = line.find_first_of(",;") != std::string::npos ? ",;" : " \t";
    std::vector<std::string> fields;
    std::size_t start = b;
    while (true) {
      std::size_t stop = line.find_first_of(separators, start);
      fields.push_back(line.substr(start, stop == std::string::npos ? std::string::npos : stop - start));
      if (stop == std::string::npos) break;
      start = stop + 1;
      if (separators[0] == ' ') {  // runs of blanks are one separator
        start = line.find_first_not_of(" \t", start);
        if (start == std::string::npos) break;
      }
    }
    std::array<double, 2> p{};
    const bool numbers = fields.size() == 2 && parse_number(fields[0], p[0]) && parse_number(fields[1], p[1]);
    const bool was_first = first;
    first = false;
    if (!numbers) {
      bool any_number = false;
      for (const std::string& f : fields) {
        double ignored = 0.0;
        any_number = any_number || parse_number(f, ignored);
      }
      if (was_first && !any_number) continue;  // the header
      excaplan::detail::raise("key '" + key + "' ('" + file + "') line " + std::to_string(number) +
                              ": expected two numbers x,z, got '" + line + "'");
    }
    if (!std::isfinite(p[0]) || !std::isfinite(p[1]))
      excaplan::detail::raise("key '" + key + "' ('" + file + "') line " + std::to_string(number) +
                              ": x and z must be finite");
    if (!pts.empty() && !(p[0] > pts.back()[0]))
      excaplan::detail::raise("key '" + key + "' ('" + file + "') line " + std::to_string(number) +
                              ": x must increase (x = " + excaplan::detail::format_number(p[0]) + " after " +
                              excaplan::detail::format_number(pts.back()[0]) + ")");
    pts.push_back(p);
  }
  return pts;
}

// A terrain curve: coefficients [a0, a1, …], {"points": [[x, z], …]} or {"csv": "file"} (a path
// relative to the scenario's folder), sampled points covering [x_min, x_max].
EXCAPLAN_INLINE TerrainCurve terrain_curve(const JsonReader& t, const std::string& key, const std::string& path,
                                           double x_min, double x_max) {
  const Json& v = t.at(key);
  const std::string where = t.key_path(key);
  if (v.is_array()) return Polynomial(coefficients(t, key), where + " polynomial");
  if (!v.is_object())
    excaplan::detail::raise("key '" + where +
                            "' must be a list of coefficients, or an object with 'points' or 'csv'");
  const JsonReader c = t.object(key);
  c.only({"points", "csv"});
  if (c.has("points") == c.has("csv"))
    excaplan::detail::raise("key '" + where + "' must have exactly one of 'points' or 'csv'");
  std::vector<std::array<double, 2>> pts;
  if (c.has("points")) {
    const Json& p = c.at("points");
    const std::string pk = c.key_path("points");
    if (!p.is_array()) excaplan::detail::raise("key '" + pk + "' must be a list of [x, z] points");
    for (std::size_t i = 0; i < p.size(); ++i) {
      const std::string pi = pk + "[" + std::to_string(i) + "]";
      const Json& q = p[i];
      if (!q.is_array() || q.size() != 2) excaplan::detail::raise("key '" + pi + "' must be a point [x, z]");
      pts.push_back({JsonReader::as_number(q[0], pi + "[0]"), JsonReader::as_number(q[1], pi + "[1]")});
      if (i > 0 && !(pts[i][0] > pts[i - 1][0]))
        excaplan::detail::raise("key '" + pi + "': x must increase (x = " + excaplan::detail::format_number(pts[i][0]) +
                                " after " + excaplan::detail::format_number(pts[i - 1][0]) + ")");
    }
    check_coverage(pts, "key '" + pk + "'", x_min, x_max);
  } else {
    const std::string file = c.string("csv");
    const std::string ck = c.key_path("csv");
    if (file.empty()) excaplan::detail::raise("key '" + ck + "' must name a file");
    const std::string resolved = file[0] == '/' ? file : parent_directory(path) + file;
    pts = read_csv_points(resolved, ck);
    check_coverage(pts, "key '" + ck + "' ('" + resolved + "')", x_min, x_max);
  }
  return HeightField::from_points(pts, where);
}

EXCAPLAN_INLINE void apply_soil(const JsonReader& s, Soil& soil) {
  s.only({"density", "cohesion", "friction_angle", "tool_friction_angle", "adhesion", "surcharge_from_bucket_fill"});
  if (s.has("density")) soil.density = s.number("density");
  if (s.has("cohesion")) soil.cohesion = s.number("cohesion");
  if (s.has("friction_angle")) soil.friction_angle = s.number("friction_angle");
  if (s.has("tool_friction_angle")) soil.tool_friction_angle = s.number("tool_friction_angle");
  if (s.has("adhesion")) soil.adhesion = s.number("adhesion");
  if (s.has("surcharge_from_bucket_fill")) soil.surcharge_from_bucket_fill = s.boolean("surcharge_from_bucket_fill");
}

EXCAPLAN_INLINE void apply_friction(const JsonReader& f, Friction& friction) {
  f.only({"coulomb", "static", "stribeck_velocity", "stribeck_exponent", "viscous", "load_coefficient"});
  if (f.has("coulomb")) friction.coulomb = f.fixed<4>("coulomb");
  if (f.has("static")) friction.static_force = f.fixed<4>("static");
  if (f.has("stribeck_velocity")) friction.stribeck_velocity = f.fixed<4>("stribeck_velocity");
  if (f.has("stribeck_exponent")) friction.stribeck_exponent = f.number("stribeck_exponent");
  if (f.has("viscous")) friction.viscous = f.fixed<4>("viscous");
  if (f.has("load_coefficient")) friction.load_coefficient = f.number("load_coefficient");
}

EXCAPLAN_INLINE Scenario scenario_from_json_impl(const Json& j, const std::string& path) {
  Scenario sc;
  sc.path = path;
  const JsonReader top(j, "");
  top.only({"name", "description", "machine", "terrain", "swing_dig", "start_q_theta", "dump", "soil", "friction",
            "passes", "sim"});
  sc.name = top.has("name") ? top.string("name") : file_stem(path);
  sc.description = top.has("description") ? top.string("description") : std::string();

  // Machine: the built-in name or a file beside (or relative to) the scenario.
  // The file's friction and soil sections go to the plant's parameters, not to the machine.
  const std::string machine = top.string("machine");
  if (machine == "hx300l_class") {
    sc.machine_source = machine;
    sc.machine = hx300l_class();
    sc.plant_parameters = PlantParameters{};
  } else {
    sc.machine_source = (!machine.empty() && machine[0] == '/') ? machine : parent_directory(path) + machine;
    try {
      const Json file = read_json_file(sc.machine_source);
      sc.machine = machine_from_json(file);
      sc.plant_parameters = plant_parameters_from_json(file);
    } catch (const excaplan::invalid_argument& e) {
      excaplan::detail::raise("key 'machine' (" + sc.machine_source + "): " + bare_message(e));
    }
  }
  if (top.has("soil")) apply_soil(top.object("soil"), sc.plant_parameters.soil);
  if (top.has("friction")) apply_friction(top.object("friction"), sc.plant_parameters.friction);
  if (top.has("soil") || top.has("friction")) {
    try {
      validate(sc.plant_parameters);
    } catch (const excaplan::invalid_argument& e) {
      excaplan::detail::raise("keys 'soil'/'friction' override: " + bare_message(e));
    }
  }

  const JsonReader t = top.object("terrain");
  t.only({"surface", "target", "x_min", "x_max", "max_wall_slope_deg"});
  if (t.has("max_wall_slope_deg"))
    sc.max_wall_slope = bounded_number(t, "max_wall_slope_deg", 1.0, 89.0, "deg") * M_PI / 180.0;
  // Within 100 m of the machine, and at least kMinRegionLength long: a shorter region holds
  // no dig (1 cm failed in the planner's NLP, with no word of the cause).
  const double x_min = bounded_number(t, "x_min", -kMaxTerrainX, kMaxTerrainX, "m");
  const double x_max = bounded_number(t, "x_max", -kMaxTerrainX, kMaxTerrainX, "m");
  // (x_min >= x_max is Terrain's error; 1e-9: [7, 7.1] is 0.1 m long.)
  if (x_max > x_min && x_max - x_min < kMinRegionLength - 1e-9)
    excaplan::detail::raise("keys 'terrain.x_min', 'terrain.x_max': the dig region [" +
                            excaplan::detail::format_number(x_min) + ", " + excaplan::detail::format_number(x_max) +
                            "] m is shorter than " + excaplan::detail::format_number(kMinRegionLength) + " m");
  TerrainCurve surface = terrain_curve(t, "surface", path, x_min, x_max);
  TerrainCurve target = terrain_curve(t, "target", path, x_min, x_max);
  try {
    sc.task.terrain = Terrain(std::move(surface), std::move(target), x_min, x_max);
  } catch (const excaplan::invalid_argument& e) {
    excaplan::detail::raise("key 'terrain': " + bare_message(e));
  }

  const Limits& lim = sc.machine.limits;
  const auto check_swing = [&](double psi, const std::string& key) {
    if (psi < lim.swing_angle_min || psi > lim.swing_angle_max)
      excaplan::detail::raise("key '" + key + "' = " + excaplan::detail::format_number(psi) +
                              " is outside the swing limits [" + excaplan::detail::format_number(lim.swing_angle_min) +
                              ", " + excaplan::detail::format_number(lim.swing_angle_max) + "]");
  };
  sc.task.swing_dig = top.number("swing_dig");
  check_swing(sc.task.swing_dig, "swing_dig");

  // The geometry checks need the model (linkage and inverse kinematics).
  const Model model(sc.machine);
  sc.task.start_q_theta = top.fixed<4>("start_q_theta");
  check_swing(sc.task.start_q_theta(0), "start_q_theta[0]");
  const LinkageStatus start_status = model.linkage().check_angles(sc.task.start_q_theta);
  if (start_status != LinkageStatus::ok)
    excaplan::detail::raise(std::string("key 'start_q_theta' is ") + to_string(start_status) +
                            ": a joint angle lies outside the range its cylinder stroke reaches");

  const JsonReader d = top.object("dump");
  d.only({"swing", "tip"});
  sc.task.dump_swing = d.number("swing");
  check_swing(sc.task.dump_swing, "dump.swing");
  sc.task.dump_tip = d.fixed<3>("tip");
  if (sc.task.dump_tip(2) > M_PI)
    excaplan::detail::raise("key 'dump.tip' has theta = " + std::to_string(sc.task.dump_tip(2)) +
                            " > pi: the loaded bucket would spill onto the wrist");
  const InverseKinematicsResult ik = model.inverse_kinematics(sc.task.dump_tip, sc.task.dump_swing);
  if (!ik.ok())
    excaplan::detail::raise(std::string("key 'dump.tip' is ") + to_string(ik.status) +
                            ": the machine cannot put its bucket tip at [" + std::to_string(sc.task.dump_tip(0)) + ", " +
                            std::to_string(sc.task.dump_tip(1)) + ", " + std::to_string(sc.task.dump_tip(2)) + "]");

  sc.passes = positive_integer(top, "passes", kMaxPasses);

  const JsonReader s = top.object("sim");
  s.only({"dt_plant", "dt_mpc", "horizon"});
  sc.sim.dt_plant = s.number("dt_plant");
  if (!(sc.sim.dt_plant > 0.0)) excaplan::detail::raise("key 'sim.dt_plant' must be positive");
  sc.sim.dt_plant = bounded_number(s, "dt_plant", kMinDtPlant, kMaxDtPlant, "s");
  sc.sim.dt_mpc = bounded_number(s, "dt_mpc", kMinDtPlant, kMaxDtMpc, "s");
  sc.sim.horizon = positive_integer(s, "horizon", kMaxHorizon);
  if (!(sc.sim.dt_mpc >= sc.sim.dt_plant))
    excaplan::detail::raise("key 'sim.dt_mpc' must not be below 'sim.dt_plant'");
  const double ratio = sc.sim.dt_mpc / sc.sim.dt_plant;
  if (std::abs(ratio - std::round(ratio)) > 1e-6 * ratio)
    excaplan::detail::raise("key 'sim.dt_mpc' must be an integer multiple of 'sim.dt_plant' (ratio " +
                            std::to_string(ratio) + ")");
  return sc;
}

}  // namespace detail

EXCAPLAN_INLINE Scenario scenario_from_json(const Json& j, const std::string& path) {
  try {
    return detail::scenario_from_json_impl(j, path);
  } catch (const excaplan::invalid_argument& e) {
    excaplan::detail::raise("scenario '" + path + "': " + detail::bare_message(e));
  }
}

EXCAPLAN_INLINE Scenario load_scenario(const std::string& path) {
  return scenario_from_json(read_json_file(path), path);
}

}  // namespace excaplan::io
