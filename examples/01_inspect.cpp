// excaplan_inspect: prints the model of one machine at one configuration as a JSON object.
//
//   excaplan_inspect [--machine FILE] (--q-theta a,b,c,d | --q-L a,b,c,d) [--qdot-theta a,b,c,d]
//
// Keys: q_theta, q_L, tip ([x, z, theta] in F_C), J_theta, M_theta, C_theta, G_theta, M_L, h_L
// (h_L at qdot_L = J_theta qdot_theta). Matrices are lists of rows.
#include "excaplan/io/json.hpp"
#include "excaplan/io/machine_json.hpp"
#include "excaplan/model/model.hpp"

#include <cstdlib>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>

namespace {

[[noreturn]] void fail(const std::string& why) {
  std::cerr << "excaplan_inspect: " << why << '\n';
  std::exit(2);
}

Eigen::Vector4d parse_vector(const std::string& flag, const std::string& text) {
  Eigen::Vector4d v;
  std::stringstream ss(text);
  std::string item;
  int n = 0;
  // getline drops a trailing empty field: "1,2,3,4," would pass as four numbers.
  if (text.empty() || text.back() == ',') fail(flag + " takes exactly 4 comma-separated numbers");
  while (std::getline(ss, item, ',')) {
    if (n == 4) fail(flag + " takes exactly 4 comma-separated numbers");
    std::size_t used = 0;
    double x = 0.0;
    try {
      x = std::stod(item, &used);
    } catch (const std::out_of_range&) {
      fail(flag + ": '" + item + "' is not a finite number");
    } catch (const std::exception&) {
      fail(flag + ": '" + item + "' is not a number");
    }
    if (used != item.size() || !std::isfinite(x)) fail(flag + ": '" + item + "' is not a finite number");
    v(n++) = x;
  }
  if (n != 4) fail(flag + " takes exactly 4 comma-separated numbers");
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  using namespace excaplan;
  std::string machine = "hx300l_class";
  Eigen::Vector4d q_theta, q_L, qdot_theta = Eigen::Vector4d::Zero();
  bool have_theta = false, have_L = false;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) fail(arg + " needs a value");
      return argv[++i];
    };
    if (arg == "--machine") {
      machine = value();
    } else if (arg == "--q-theta") {
      q_theta = parse_vector(arg, value());
      have_theta = true;
    } else if (arg == "--q-L") {
      q_L = parse_vector(arg, value());
      have_L = true;
    } else if (arg == "--qdot-theta") {
      qdot_theta = parse_vector(arg, value());
    } else if (arg == "--help" || arg == "-h") {
      std::cout << "usage: excaplan_inspect [--machine FILE] (--q-theta a,b,c,d | --q-L a,b,c,d) "
                   "[--qdot-theta a,b,c,d]\n";
      return 0;
    } else {
      fail("unknown argument '" + arg + "'");
    }
  }
  if (have_theta == have_L) fail("give exactly one of --q-theta and --q-L");

  MachineParameters parameters;
  try {
    parameters = io::load_machine(machine);
  } catch (const std::exception& e) {
    // The reader names the key; say which file it was in, unless it already did.
    std::string why = e.what();
    if (why.rfind("excaplan: ", 0) == 0) why.erase(0, 10);
    fail(why.find(machine) == std::string::npos ? "--machine '" + machine + "': " + why : why);
  }
  try {
    const Model model(parameters);
    const Linkage& linkage = model.linkage();
    if (have_theta) {
      const LinkageStatus s = linkage.try_cylinder_lengths(q_theta, q_L);
      if (s != LinkageStatus::ok)
        fail(std::string("--q-theta is ") + to_string(s) + " (joint angles outside the strokes' region)");
    } else {
      const LinkageStatus s = linkage.try_joint_angles(q_L, q_theta);
      if (s != LinkageStatus::ok) fail(std::string("--q-L is ") + to_string(s) + " (outside the cylinder strokes)");
    }
    const Eigen::Matrix4d J_theta = linkage.jacobian_theta(q_theta);
    const JointSpaceTerms<double> joint = model.joint_dynamics().terms(q_theta, qdot_theta);
    const Eigen::Vector4d qdot_L = J_theta * qdot_theta;
    const CylinderSpaceTerms<double> cyl = model.cylinder_dynamics().terms(q_L, qdot_L);

    io::Json out;
    out["machine"] = model.parameters().name;
    out["q_theta"] = io::to_json_array(q_theta);
    out["q_L"] = io::to_json_array(q_L);
    out["qdot_theta"] = io::to_json_array(qdot_theta);
    out["qdot_L"] = io::to_json_array(qdot_L);
    out["tip"] = io::to_json_array(model.tip_pose(q_theta));
    out["J_theta"] = io::to_json_array(J_theta);
    out["M_theta"] = io::to_json_array(joint.M);
    out["C_theta"] = io::to_json_array(joint.C);
    out["G_theta"] = io::to_json_array(joint.G);
    out["M_L"] = io::to_json_array(cyl.M_L);
    out["h_L"] = io::to_json_array(cyl.h_L);
    std::cout << out.dump(2) << '\n';
  } catch (const std::exception& e) {
    fail(e.what());
  }
  return 0;
}
