// excaplan as a subproject: the core's model round trip g_L(g_theta(q)) = q.
#include <excaplan/model/model.hpp>

#include <iostream>

int main() {
  const excaplan::Model model;
  const Eigen::Vector4d q_theta(0.3, -0.6, 1.9, 0.4);
  const double error = (model.joint_angles(model.cylinder_lengths(q_theta)) - q_theta).cwiseAbs().maxCoeff();
  std::cout << "subproject_consumer: round-trip error " << error << '\n';
  return error < 1e-10 ? 0 : 1;
}
