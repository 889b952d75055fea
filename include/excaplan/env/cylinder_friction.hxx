#pragma once
/// @file cylinder_friction.hxx
/// @brief Definitions of cylinder_friction.hpp (included by it in header-only mode; compiled by
///        src/env/cylinder_friction.cpp into excaplan::compiled otherwise).
#include "excaplan/env/cylinder_friction.hpp"

#include <cmath>
#include <string>

namespace excaplan {

EXCAPLAN_INLINE void validate(const Friction& f) {
  const auto require = [](bool ok, const char* key, const char* what) {
    if (!ok) detail::raise(std::string("plant parameter '") + key + "' " + what);
  };
  const auto non_negative = [](double v) { return std::isfinite(v) && v >= 0.0; };
  const auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  for (int i = 0; i < 4; ++i) {
    require(non_negative(f.coulomb(i)), "friction.coulomb", "must be finite and non-negative");
    require(non_negative(f.static_force(i)), "friction.static", "must be finite and non-negative");
    require(positive(f.stribeck_velocity(i)), "friction.stribeck_velocity", "must be finite and positive");
    require(non_negative(f.viscous(i)), "friction.viscous", "must be finite and non-negative");
  }
  require(positive(f.stribeck_exponent), "friction.stribeck_exponent", "must be finite and positive");
  require(non_negative(f.load_coefficient), "friction.load_coefficient", "must be finite and non-negative");
}

EXCAPLAN_INLINE CylinderFriction::CylinderFriction() : CylinderFriction(Friction{}) {}

EXCAPLAN_INLINE CylinderFriction::CylinderFriction(const Friction& parameters, const Options& options)
    : p_(parameters), options_(options) {
  for (int j = 0; j < 4; ++j) {
    const bool ok = std::isfinite(p_.coulomb(j)) && p_.coulomb(j) >= 0.0 &&
                    std::isfinite(p_.static_force(j)) && p_.static_force(j) >= 0.0 &&
                    std::isfinite(p_.stribeck_velocity(j)) && p_.stribeck_velocity(j) > 0.0 &&
                    std::isfinite(p_.viscous(j)) && p_.viscous(j) >= 0.0;
    if (!ok) detail::raise("CylinderFriction: friction parameters must be finite and non-negative, "
                           "stribeck_velocity positive");
    if (!(std::isfinite(options_.sign_smoothing(j)) && options_.sign_smoothing(j) > 0.0))
      detail::raise("CylinderFriction: sign_smoothing must be finite and positive");
  }
  if (!(std::isfinite(p_.stribeck_exponent) && p_.stribeck_exponent > 0.0))
    detail::raise("CylinderFriction: stribeck_exponent must be finite and positive");
  if (!(std::isfinite(p_.load_coefficient) && p_.load_coefficient >= 0.0))
    detail::raise("CylinderFriction: load_coefficient must be finite and non-negative");
}

}  // namespace excaplan
