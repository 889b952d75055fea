#pragma once
/// @file linear_algebra.hpp
/// @brief Dense checks the tests share, compiled once in support/linear_algebra.cpp.
///
/// Eigen's symmetric eigensolver and a fixed-size chain of products cost several seconds of
/// template instantiation in every translation unit that spells them out; through these
/// dynamic-size functions they are instantiated once for the whole suite.

#include <Eigen/Core>

namespace excaplan::test {

/// The smallest eigenvalue of the symmetric matrix S (only its lower triangle is read).
double min_symmetric_eigenvalue(const Eigen::MatrixXd& S);

/// Q + AᵀPA − AᵀPB (R + BᵀPB)⁻¹ BᵀPA − P: zero when P solves the discrete algebraic Riccati
/// equation of (A, B, Q, R).
Eigen::MatrixXd discrete_riccati_residual(const Eigen::MatrixXd& A, const Eigen::MatrixXd& B,
                                          const Eigen::MatrixXd& Q, const Eigen::MatrixXd& R,
                                          const Eigen::MatrixXd& P);

}  // namespace excaplan::test
