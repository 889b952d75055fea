// Fuzz-style robustness of the file readers (issue 12): deterministically mutated and truncated
// copies of the shipped scenario, machine and terrain CSV files either load, or fail with
// excaplan::invalid_argument and a one-line message. Never another exception type, never a
// crash, never a long computation.
#include "excaplan/io/json_value.hpp"
#include "excaplan/io/machine_json.hpp"
#include "excaplan/io/scenario_json.hpp"
#include "excaplan/model/model.hpp"

#include <catch2/catch.hpp>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <vector>

using namespace excaplan;
namespace fs = std::filesystem;

namespace {

std::string read_text(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  REQUIRE(in);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

void write_text(const fs::path& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  REQUIRE(out);
  out << text;
}

/// Deterministic across standard libraries: mt19937's output is specified, the distributions'
/// are not, so only the raw engine and modulo are used.
struct Mutator {
  std::mt19937 rng;
  explicit Mutator(unsigned seed) : rng(seed) {}
  std::size_t below(std::size_t n) { return n == 0 ? 0 : std::size_t(rng()) % n; }

  /// The [begin, end) spans of the number tokens in a JSON or CSV text.
  static std::vector<std::pair<std::size_t, std::size_t>> numbers(const std::string& t) {
    std::vector<std::pair<std::size_t, std::size_t>> spans;
    for (std::size_t i = 0; i < t.size();) {
      const bool starts = (t[i] >= '0' && t[i] <= '9') || (t[i] == '-' && i + 1 < t.size() && t[i + 1] >= '0' && t[i + 1] <= '9');
      if (!starts || (i > 0 && (std::isalnum(static_cast<unsigned char>(t[i - 1])) || t[i - 1] == '_'))) {
        ++i;
        continue;
      }
      std::size_t j = i + 1;
      while (j < t.size() && (std::isdigit(static_cast<unsigned char>(t[j])) || t[j] == '.' || t[j] == 'e' ||
                              t[j] == 'E' || t[j] == '-' || t[j] == '+'))
        ++j;
      spans.emplace_back(i, j);
      i = j;
    }
    return spans;
  }

  /// The spans of `"key": ` plus its value up to the next ',' at the same depth (or the closing
  /// bracket), so that erasing it deletes one key (and maybe leaves a trailing comma).
  static std::vector<std::pair<std::size_t, std::size_t>> keys(const std::string& t) {
    std::vector<std::pair<std::size_t, std::size_t>> spans;
    for (std::size_t i = 0; i < t.size(); ++i) {
      if (t[i] != '"') continue;
      const std::size_t close = t.find('"', i + 1);
      if (close == std::string::npos) break;
      std::size_t k = close + 1;
      while (k < t.size() && t[k] == ' ') ++k;
      if (k < t.size() && t[k] == ':') {
        int depth = 0;
        std::size_t e = k + 1;
        for (; e < t.size(); ++e) {
          const char c = t[e];
          if (c == '[' || c == '{') ++depth;
          if (c == ']' || c == '}') {
            if (depth == 0) break;
            --depth;
          }
          if (c == ',' && depth == 0) {
            ++e;
            break;
          }
        }
        spans.emplace_back(i, e);
      }
      i = close;
    }
    return spans;
  }

  /// One of: truncation, byte flips, a number replaced by an extreme or ill-typed value, a key
  /// deleted, a line duplicated. `kind` says which, for the report.
  std::string mutate(const std::string& text, std::string& kind) {
    static const char* const replacements[] = {
        "1e308", "-1e308", "1e999", "-1e999", "NaN", "nan", "Infinity", "-1", "0", "-0", "1e-320", "1e-9",
        "100000", "99999999999999999999", "4294967297", "\"12\"", "null", "true", "[]", "{}", "[1e308, -1e308]"};
    std::string t = text;
    switch (below(5)) {
      case 0: {
        kind = "truncated";
        t.resize(below(t.size()));
        break;
      }
      case 1: {
        kind = "byte flips";
        const std::size_t n = 1 + below(4);
        for (std::size_t i = 0; i < n && !t.empty(); ++i)
          t[below(t.size())] ^= static_cast<char>(1 + below(255));
        break;
      }
      case 2: {
        const auto spans = numbers(t);
        if (spans.empty()) return mutate(text, kind);
        const auto [b, e] = spans[below(spans.size())];
        const char* r = replacements[below(std::size(replacements))];
        kind = std::string("number replaced by ") + r;
        t.replace(b, e - b, r);
        break;
      }
      case 3: {
        const auto spans = keys(t);
        if (spans.empty()) return mutate(text, kind);
        const auto [b, e] = spans[below(spans.size())];
        kind = "key deleted: " + t.substr(b, std::min<std::size_t>(e - b, 40));
        t.erase(b, e - b);
        break;
      }
      default: {
        kind = "line duplicated";
        std::size_t b = below(t.size());
        b = t.rfind('\n', b);
        b = b == std::string::npos ? 0 : b + 1;
        std::size_t e = t.find('\n', b);
        e = e == std::string::npos ? t.size() : e + 1;
        t.insert(e, t.substr(b, e - b));
        break;
      }
    }
    return t;
  }
};

struct Outcome {
  int loaded = 0, rejected = 0, other = 0;
  double slowest = 0.0;
};

/// Runs `load`; records what it did. Any exception other than excaplan::invalid_argument, and
/// any message that is empty or spans lines, fails the test.
template <typename Load>
void run_one(Outcome& o, const std::string& what, Load&& load) {
  INFO(what);
  const auto t0 = std::chrono::steady_clock::now();
  try {
    load();
    ++o.loaded;
  } catch (const excaplan::invalid_argument& e) {
    const std::string m = e.what();
    INFO("message: " << m);
    CHECK(m.size() > std::string("excaplan: ").size());
    CHECK(m.find('\n') == std::string::npos);
    ++o.rejected;
  } catch (const std::exception& e) {
    ++o.other;
    FAIL_CHECK("not excaplan::invalid_argument: " << e.what());
  } catch (...) {
    ++o.other;
    FAIL_CHECK("a non-std exception");
  }
  o.slowest = std::max(o.slowest, std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
}

fs::path scratch_directory(const std::string& name) {
  const fs::path dir = fs::path(EXCAPLAN_BINARY_DIR) / "tests" / "reader_fuzz" / name;
  fs::remove_all(dir);
  fs::create_directories(dir);
  return dir;
}

const std::string kSource = EXCAPLAN_SOURCE_DIR;

}  // namespace

TEST_CASE("reader fuzz: 150 mutated scenario files load or fail with a one-line excaplan error", "[io][scenario][fuzz]") {
  const fs::path dir = scratch_directory("scenario");
  // The bases: the shipped scenarios, the CLI test's trench, and one that reads its machine
  // from a file beside it (so that a mutated machine file is read through the scenario).
  std::vector<std::pair<std::string, std::string>> bases;
  for (const char* name : {"shallow", "deep", "trench_sampled"}) {
    std::string s = read_text(kSource + "/examples/scenarios/" + name + ".json");
    // deep.json names the machine file by a path relative to its folder: here, the copy beside.
    const std::string from = "\"machine\": \"../../data/hx300l_class.json\"";
    if (const std::size_t at = s.find(from); at != std::string::npos) s.replace(at, from.size(), "\"machine\": \"machine.json\"");
    bases.emplace_back(name, s);
  }
  bases.emplace_back("small_trench", read_text(kSource + "/tests/data/small_trench.json"));
  {
    std::string s = bases.front().second;
    const std::string from = "\"machine\": \"hx300l_class\"";
    const std::size_t at = s.find(from);
    REQUIRE(at != std::string::npos);
    s.replace(at, from.size(), "\"machine\": \"machine.json\"");
    bases.emplace_back("with_machine_file", s);
  }
  const std::string csv = read_text(kSource + "/examples/scenarios/trench_sampled_ground.csv");
  const std::string machine = read_text(kSource + "/data/hx300l_class.json");

  // Unmutated, every base loads: otherwise the rejections below would prove nothing.
  write_text(dir / "trench_sampled_ground.csv", csv);
  write_text(dir / "machine.json", machine);
  for (const auto& [name, text] : bases) {
    write_text(dir / "base.json", text);
    INFO(name);
    CHECK_NOTHROW(io::load_scenario((dir / "base.json").string()));
  }

  Mutator m(12);
  Outcome o;
  for (int i = 0; i < 150; ++i) {
    const auto& [name, text] = bases[m.below(bases.size())];
    std::string kind;
    // Mostly the scenario; sometimes the CSV it reads or the machine file instead.
    const bool machine_file = name == "with_machine_file" || name == "deep";
    const std::size_t target = name == "trench_sampled" || machine_file ? m.below(3) : 0;
    write_text(dir / "trench_sampled_ground.csv", target == 1 && name == "trench_sampled" ? m.mutate(csv, kind) : csv);
    write_text(dir / "machine.json", target == 1 && machine_file ? m.mutate(machine, kind) : machine);
    const std::string scenario = target == 1 ? text : m.mutate(text, kind);
    const fs::path file = dir / ("variant_" + std::to_string(i) + ".json");
    write_text(file, scenario);
    run_one(o, "variant " + std::to_string(i) + " of " + name + " (" + (target == 1 ? "its data file: " : "") + kind + ")",
            [&] { io::load_scenario(file.string()); });
  }
  INFO("loaded " << o.loaded << ", rejected " << o.rejected << ", other " << o.other << ", slowest " << o.slowest << " s");
  CHECK(o.other == 0);
  CHECK(o.loaded + o.rejected == 150);
  // Both outcomes occur, or the mutations were too weak or too strong to mean much.
  CHECK(o.rejected >= 50);
  CHECK(o.loaded >= 5);
  // A hang detector, not a timing test: a variant loads in milliseconds (measured: slowest
  // 0.02 s in Release), so 10 s only trips on a reader that computes with a mutated size.
  CHECK(o.slowest < 10.0);
}

TEST_CASE("reader fuzz: 150 mutated machine files load or fail with a one-line excaplan error", "[io][parameters][fuzz]") {
  const fs::path dir = scratch_directory("machine");
  const std::string machine = read_text(kSource + "/data/hx300l_class.json");
  write_text(dir / "base.json", machine);
  REQUIRE_NOTHROW(io::load_machine((dir / "base.json").string()));
  Mutator m(1212);
  Outcome o;
  for (int i = 0; i < 150; ++i) {
    std::string kind;
    const fs::path file = dir / ("variant_" + std::to_string(i) + ".json");
    write_text(file, m.mutate(machine, kind));
    run_one(o, "variant " + std::to_string(i) + " (" + kind + ")", [&] {
      const MachineParameters p = io::load_machine(file.string());
      const Model model(p);  // what every program does next: it must accept what the reader did
      (void)model;
    });
  }
  INFO("loaded " << o.loaded << ", rejected " << o.rejected << ", other " << o.other << ", slowest " << o.slowest << " s");
  CHECK(o.other == 0);
  CHECK(o.loaded + o.rejected == 150);
  CHECK(o.rejected >= 50);
  CHECK(o.loaded >= 5);
  CHECK(o.slowest < 10.0);  // a hang detector, as above
}
