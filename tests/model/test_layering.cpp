// model/ cannot reach the plant's data: MachineParameters has no friction or soil member, no
// model/ header declares (or includes a header that declares) the Friction or Soil types, and
// no model/ file includes anything from outside model/ but common.hpp, config.hpp and the
// linear algebra of detail/ (which itself includes no more than common.hpp). Planners
// and the observer take a Model, so what a Model cannot reach they cannot see
// (docs/plant.md, What the plant knows).
//
// This file includes model/ headers only, and is its own translation unit in a unity build of the
// tests (tests/CMakeLists.txt): the checks below see what a model/ user sees.
#include "excaplan/model/cylinder_dynamics.hpp"
#include "excaplan/model/dynamics.hpp"
#include "excaplan/model/kinematics.hpp"
#include "excaplan/model/linkage.hpp"
#include "excaplan/model/machine_parameters.hpp"
#include "excaplan/model/model.hpp"
#include "excaplan/model/pump_flow.hpp"

#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace {

// Detection idiom: does T have a data member (or member function) named soil / friction?
template <typename T, typename = void>
struct has_soil : std::false_type {};
template <typename T>
struct has_soil<T, std::void_t<decltype(std::declval<T&>().soil)>> : std::true_type {};
template <typename T, typename = void>
struct has_friction : std::false_type {};
template <typename T>
struct has_friction<T, std::void_t<decltype(std::declval<T&>().friction)>> : std::true_type {};

// The detectors detect: a struct with such members is seen as having them.
struct WithBoth {
  int soil = 0, friction = 0;
};
static_assert(has_soil<WithBoth>::value && has_friction<WithBoth>::value, "the detectors must detect");

static_assert(!has_soil<excaplan::MachineParameters>::value, "MachineParameters must not carry the plant's soil");
static_assert(!has_friction<excaplan::MachineParameters>::value,
              "MachineParameters must not carry the plant's cylinder friction");

}  // namespace

// Name-lookup probe: qualified lookup of excaplan::Soil finds a declaration in namespace
// excaplan itself if there is one, and only otherwise follows the using-directive to the probe.
// So excaplan::Soil names the probe's type exactly when no header included above declares it.
namespace layering_probe {
struct Soil {};
struct Friction {};
struct PlantParameters {};
}  // namespace layering_probe
namespace excaplan {
using namespace layering_probe;
}  // namespace excaplan

static_assert(std::is_same_v<excaplan::Soil, layering_probe::Soil>, "a model/ header reaches excaplan::Soil");
static_assert(std::is_same_v<excaplan::Friction, layering_probe::Friction>, "a model/ header reaches excaplan::Friction");
static_assert(std::is_same_v<excaplan::PlantParameters, layering_probe::PlantParameters>,
              "a model/ header reaches excaplan::PlantParameters");

TEST_CASE("model/: MachineParameters has no soil or friction, and no model/ header reaches their types",
          "[model][layering]") {
  // The compile-time checks above are the test; these repeat them where a report shows them.
  CHECK_FALSE(has_soil<excaplan::MachineParameters>::value);
  CHECK_FALSE(has_friction<excaplan::MachineParameters>::value);
  CHECK(std::is_same_v<excaplan::Soil, layering_probe::Soil>);
  CHECK(std::is_same_v<excaplan::Friction, layering_probe::Friction>);
}

TEST_CASE("model/ includes nothing from outside model/ but common.hpp, config.hpp and detail/", "[model][layering]") {
  namespace fs = std::filesystem;
  const fs::path root = fs::path(EXCAPLAN_SOURCE_DIR) / "include" / "excaplan";
  const std::string marker = "#include \"excaplan/";
  int files = 0, includes = 0;
  std::vector<std::string> outside;
  std::vector<fs::directory_entry> entries;
  for (const char* folder : {"model", "detail"})
    for (const fs::directory_entry& e : fs::directory_iterator(root / folder)) entries.push_back(e);
  for (const fs::directory_entry& e : entries) {
    const bool in_detail = e.path().parent_path().filename() == "detail";
    const std::string ext = e.path().extension().string();
    if (ext != ".hpp" && ext != ".hxx") continue;
    ++files;
    std::ifstream in(e.path());
    REQUIRE(in);
    std::string line;
    while (std::getline(in, line)) {
      const std::size_t at = line.find(marker);
      if (at == std::string::npos || line.find_first_not_of(" \t") != at) continue;
      ++includes;
      const std::string target = line.substr(at + marker.size() - std::string("excaplan/").size());
      const bool allowed = (!in_detail && target.rfind("excaplan/model/", 0) == 0) ||
                           (!in_detail && target.rfind("excaplan/detail/", 0) == 0) ||
                           target.rfind("excaplan/common.hpp\"", 0) == 0 || target.rfind("excaplan/config.hpp\"", 0) == 0;
      if (!allowed) outside.push_back(e.path().filename().string() + ": " + line);
    }
  }
  CHECK(files >= 9);      // the folders were found and read
  CHECK(includes >= 10);  // and its includes were seen
  std::string listing;
  for (const std::string& o : outside) listing += o + "\n";
  INFO(listing);
  CHECK(outside.empty());
}
