#pragma once
/// @file soil_ledger.hpp
/// @brief Where the plant's soil went: the volumes that move between the terrain profile, the
///        bucket and the outside, so that terrain + bucket + dumped stays constant.

namespace excaplan {

/// @brief Cumulative soil volumes of a Plant, m³ (areas of the 2-D profile times the bucket
///        width). With V_T the profile's integral over its grid times the width and V_p the
///        bucket's content, every step keeps
///          V_T + V_p + dumped + spilled_off_profile = const,
///        because V_T falls by `removed` and rises by `spilled`, while V_p gains `removed` and
///        loses `spilled`, `spilled_off_profile` and `dumped`. Plant::set_payload_volume() is a
///        set-up call outside this balance: it fills or empties the bucket from nowhere.
struct SoilLedger {
  double removed = 0.0;              ///< cut from the profile by the tip path
  double spilled = 0.0;              ///< fell from an over-full bucket back onto the profile
  double spilled_off_profile = 0.0;  ///< fell from the bucket while it was away from the profile's plane
  double dumped = 0.0;               ///< emptied by Plant::dump_payload()
};

}  // namespace excaplan
