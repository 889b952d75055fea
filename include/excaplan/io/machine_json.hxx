#pragma once
/// @file machine_json.hxx
/// @brief Definitions of machine_json.hpp and of the machine half of json_value.hpp (included by
///        machine_json.hpp in header-only mode; compiled by src/io/machine_json.cpp into
///        excaplan::compiled otherwise).
#include "excaplan/io/machine_json.hpp"

#include "excaplan/io/json.hpp"
#include "excaplan/io/json_value.hpp"

#include <fstream>
#include <string>

namespace excaplan::io {

namespace detail {

EXCAPLAN_INLINE RigidBody read_body(const JsonReader& r, const char* com_key) {
  r.only({"mass", com_key, "inertia_about_com"});
  RigidBody b;
  b.mass = r.number("mass");
  b.com = r.fixed<3>(com_key);
  b.inertia_about_com = r.fixed<3>("inertia_about_com");
  return b;
}

EXCAPLAN_INLINE Json write_body(const RigidBody& b, const char* com_key) {
  return Json{{"mass", b.mass}, {com_key, to_json_array(b.com)}, {"inertia_about_com", to_json_array(b.inertia_about_com)}};
}

}  // namespace detail

EXCAPLAN_INLINE MachineParameters machine_from_json(const Json& j) {
  MachineParameters m;
  const JsonReader top(j, "");
  top.only({"name", "description", "gravity", "geometry", "inertia", "payload", "limits", "bucket_capacity",
            "friction", "soil"});
  m.name = top.string("name");
  m.description = top.has("description") ? top.string("description") : std::string();
  m.gravity = top.number("gravity");

  const JsonReader g = top.object("geometry");
  g.only({"boom_foot_in_cabin", "boom_length", "arm_length", "bucket_length", "boom_cylinder_base_in_cabin",
          "boom_cylinder_rod_in_boom", "arm_cylinder_base_in_boom", "arm_cylinder_rod_in_arm",
          "bucket_cylinder_base_in_arm", "guide_link_pivot_in_arm", "guide_link_length", "h_link_length",
          "h_link_pin_in_bucket", "bucket_heel_in_bucket", "bucket_width"});
  Geometry& ge = m.geometry;
  ge.boom_foot_in_cabin = g.fixed<2>("boom_foot_in_cabin");
  ge.boom_length = g.number("boom_length");
  ge.arm_length = g.number("arm_length");
  ge.bucket_length = g.number("bucket_length");
  ge.boom_cylinder_base_in_cabin = g.fixed<2>("boom_cylinder_base_in_cabin");
  ge.boom_cylinder_rod_in_boom = g.fixed<2>("boom_cylinder_rod_in_boom");
  ge.arm_cylinder_base_in_boom = g.fixed<2>("arm_cylinder_base_in_boom");
  ge.arm_cylinder_rod_in_arm = g.fixed<2>("arm_cylinder_rod_in_arm");
  ge.bucket_cylinder_base_in_arm = g.fixed<2>("bucket_cylinder_base_in_arm");
  ge.guide_link_pivot_in_arm = g.fixed<2>("guide_link_pivot_in_arm");
  ge.guide_link_length = g.number("guide_link_length");
  ge.h_link_length = g.number("h_link_length");
  ge.h_link_pin_in_bucket = g.fixed<2>("h_link_pin_in_bucket");
  ge.bucket_heel_in_bucket = g.fixed<2>("bucket_heel_in_bucket");
  ge.bucket_width = g.number("bucket_width");

  const JsonReader in = top.object("inertia");
  in.only({"upper", "boom", "arm", "bucket"});
  m.inertia.upper = detail::read_body(in.object("upper"), "com_in_cabin");
  m.inertia.boom = detail::read_body(in.object("boom"), "com_in_boom");
  m.inertia.arm = detail::read_body(in.object("arm"), "com_in_arm");
  m.inertia.bucket = detail::read_body(in.object("bucket"), "com_in_bucket");

  const JsonReader p = top.object("payload");
  p.only({"soil_density", "com_in_bucket"});
  m.payload.soil_density = p.number("soil_density");
  m.payload.com_in_bucket = p.fixed<3>("com_in_bucket");

  const JsonReader l = top.object("limits");
  l.only({"cylinder_length_min", "cylinder_length_max", "swing_angle_min", "swing_angle_max", "force_min",
          "force_max", "velocity_min", "velocity_max", "power_max", "pump_flow_max", "pump_area_extend",
          "pump_area_retract"});
  Limits& li = m.limits;
  li.cylinder_length_min = l.fixed<3>("cylinder_length_min");
  li.cylinder_length_max = l.fixed<3>("cylinder_length_max");
  li.swing_angle_min = l.number("swing_angle_min");
  li.swing_angle_max = l.number("swing_angle_max");
  li.force_min = l.fixed<4>("force_min");
  li.force_max = l.fixed<4>("force_max");
  li.velocity_min = l.fixed<4>("velocity_min");
  li.velocity_max = l.fixed<4>("velocity_max");
  li.power_max = l.number("power_max");
  li.pump_flow_max = l.fixed<2>("pump_flow_max");
  li.pump_area_extend = l.matrix("pump_area_extend", 2, 4);
  li.pump_area_retract = l.matrix("pump_area_retract", 2, 4);

  const JsonReader c = top.object("bucket_capacity");
  c.only({"volume_max", "theta_empty", "theta_full"});
  m.bucket_capacity.volume_max = c.number("volume_max");
  m.bucket_capacity.theta_empty = c.number("theta_empty");
  m.bucket_capacity.theta_full = c.number("theta_full");

  // The plant's sections belong to the file: checked here, returned by plant_parameters_from_json.
  (void)plant_parameters_from_json(j);

  validate(m);
  return m;
}

EXCAPLAN_INLINE PlantParameters plant_parameters_from_json(const Json& j) {
  PlantParameters p;
  const JsonReader top(j, "");
  const JsonReader f = top.object("friction");
  f.only({"coulomb", "static", "stribeck_velocity", "stribeck_exponent", "viscous", "load_coefficient"});
  Friction& fr = p.friction;
  fr.coulomb = f.fixed<4>("coulomb");
  fr.static_force = f.fixed<4>("static");
  fr.stribeck_velocity = f.fixed<4>("stribeck_velocity");
  fr.stribeck_exponent = f.number("stribeck_exponent");
  fr.viscous = f.fixed<4>("viscous");
  fr.load_coefficient = f.number("load_coefficient");

  const JsonReader s = top.object("soil");
  s.only({"density", "cohesion", "friction_angle", "tool_friction_angle", "adhesion", "surcharge_from_bucket_fill"});
  Soil& so = p.soil;
  so.density = s.number("density");
  so.cohesion = s.number("cohesion");
  so.friction_angle = s.number("friction_angle");
  so.tool_friction_angle = s.number("tool_friction_angle");
  so.adhesion = s.number("adhesion");
  so.surcharge_from_bucket_fill = s.boolean("surcharge_from_bucket_fill");

  validate(p);
  return p;
}

EXCAPLAN_INLINE Json machine_to_json(const MachineParameters& m, const PlantParameters& plant) {
  const Geometry& g = m.geometry;
  const Limits& l = m.limits;
  Json j;
  j["name"] = m.name;
  j["description"] = m.description;
  j["gravity"] = m.gravity;
  j["geometry"] = Json{{"boom_foot_in_cabin", to_json_array(g.boom_foot_in_cabin)},
                       {"boom_length", g.boom_length},
                       {"arm_length", g.arm_length},
                       {"bucket_length", g.bucket_length},
                       {"boom_cylinder_base_in_cabin", to_json_array(g.boom_cylinder_base_in_cabin)},
                       {"boom_cylinder_rod_in_boom", to_json_array(g.boom_cylinder_rod_in_boom)},
                       {"arm_cylinder_base_in_boom", to_json_array(g.arm_cylinder_base_in_boom)},
                       {"arm_cylinder_rod_in_arm", to_json_array(g.arm_cylinder_rod_in_arm)},
                       {"bucket_cylinder_base_in_arm", to_json_array(g.bucket_cylinder_base_in_arm)},
                       {"guide_link_pivot_in_arm", to_json_array(g.guide_link_pivot_in_arm)},
                       {"guide_link_length", g.guide_link_length},
                       {"h_link_length", g.h_link_length},
                       {"h_link_pin_in_bucket", to_json_array(g.h_link_pin_in_bucket)},
                       {"bucket_heel_in_bucket", to_json_array(g.bucket_heel_in_bucket)},
                       {"bucket_width", g.bucket_width}};
  j["inertia"] = Json{{"upper", detail::write_body(m.inertia.upper, "com_in_cabin")},
                      {"boom", detail::write_body(m.inertia.boom, "com_in_boom")},
                      {"arm", detail::write_body(m.inertia.arm, "com_in_arm")},
                      {"bucket", detail::write_body(m.inertia.bucket, "com_in_bucket")}};
  j["payload"] = Json{{"soil_density", m.payload.soil_density}, {"com_in_bucket", to_json_array(m.payload.com_in_bucket)}};
  j["limits"] = Json{{"cylinder_length_min", to_json_array(l.cylinder_length_min)},
                     {"cylinder_length_max", to_json_array(l.cylinder_length_max)},
                     {"swing_angle_min", l.swing_angle_min},
                     {"swing_angle_max", l.swing_angle_max},
                     {"force_min", to_json_array(l.force_min)},
                     {"force_max", to_json_array(l.force_max)},
                     {"velocity_min", to_json_array(l.velocity_min)},
                     {"velocity_max", to_json_array(l.velocity_max)},
                     {"power_max", l.power_max},
                     {"pump_flow_max", to_json_array(l.pump_flow_max)},
                     {"pump_area_extend", to_json_array(l.pump_area_extend)},
                     {"pump_area_retract", to_json_array(l.pump_area_retract)}};
  j["bucket_capacity"] = Json{{"volume_max", m.bucket_capacity.volume_max},
                              {"theta_empty", m.bucket_capacity.theta_empty},
                              {"theta_full", m.bucket_capacity.theta_full}};
  const Friction& f = plant.friction;
  j["friction"] = Json{{"coulomb", to_json_array(f.coulomb)},
                       {"static", to_json_array(f.static_force)},
                       {"stribeck_velocity", to_json_array(f.stribeck_velocity)},
                       {"stribeck_exponent", f.stribeck_exponent},
                       {"viscous", to_json_array(f.viscous)},
                       {"load_coefficient", f.load_coefficient}};
  const Soil& s = plant.soil;
  j["soil"] = Json{{"density", s.density},
                   {"cohesion", s.cohesion},
                   {"friction_angle", s.friction_angle},
                   {"tool_friction_angle", s.tool_friction_angle},
                   {"adhesion", s.adhesion},
                   {"surcharge_from_bucket_fill", s.surcharge_from_bucket_fill}};
  return j;
}

EXCAPLAN_INLINE MachineParameters load_machine(const std::string& path_or_name) {
  if (path_or_name == "hx300l_class") return hx300l_class();
  const Json j = read_json_file(path_or_name);
  try {
    return machine_from_json(j);
  } catch (const excaplan::invalid_argument& e) {
    excaplan::detail::raise("machine file '" + path_or_name + "': " + detail::bare_message(e));
  }
}

EXCAPLAN_INLINE PlantParameters load_plant_parameters(const std::string& path_or_name) {
  if (path_or_name == "hx300l_class") return PlantParameters{};
  const Json j = read_json_file(path_or_name);
  try {
    return plant_parameters_from_json(j);
  } catch (const excaplan::invalid_argument& e) {
    excaplan::detail::raise("machine file '" + path_or_name + "': " + detail::bare_message(e));
  }
}

EXCAPLAN_INLINE void save_machine(const MachineParameters& m, const std::string& path, const PlantParameters& plant) {
  std::ofstream out(path);
  if (!out) excaplan::detail::raise("cannot write '" + path + "'");
  out << machine_to_json(m, plant).dump(2) << '\n';
}

}  // namespace excaplan::io
