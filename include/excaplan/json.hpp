#pragma once
/// @file json.hpp
/// @brief Machine and scenario files (component excaplan::json, nlohmann-json).

#include "excaplan/io/json_value.hpp"
#include "excaplan/io/machine_json.hpp"
#include "excaplan/io/scenario_json.hpp"
