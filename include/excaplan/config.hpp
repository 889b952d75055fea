#pragma once
/// @file config.hpp
/// @brief Header-only or compiled: how the heavy definitions reach a translation unit.
///
/// By default excaplan is header-only: every header includes the `.hxx` file that holds its
/// definitions, and those definitions are `inline`. A program that links `excaplan::compiled`
/// gets `EXCAPLAN_COMPILED` defined: the headers then declare only, and the double-precision
/// definitions (MPC and AL-DDP, dig and transfer NLPs, plant, closed loop, readers) come from the
/// library, compiled once. One program uses one mode; docs/build-time.md says why and what
/// each mode costs.

#if defined(EXCAPLAN_COMPILED)
#define EXCAPLAN_HEADER_ONLY 0
/// Linkage of an out-of-class definition in a `.hxx` file.
#define EXCAPLAN_INLINE
#else
#define EXCAPLAN_HEADER_ONLY 1
#define EXCAPLAN_INLINE inline
#endif
