#pragma once
/// @file json.hpp
/// @brief Strict JSON reading helpers (component excaplan::json): every missing, mistyped or
///        unknown key is an excaplan::invalid_argument that names the key by its full path.

#include "excaplan/common.hpp"

#include <nlohmann/json.hpp>

#include <Eigen/Core>

#include <cmath>
#include <exception>
#include <fstream>
#include <initializer_list>
#include <string>

namespace excaplan::io {

using Json = nlohmann::json;

/// A JSON object being read, with the path of keys that led to it (for error messages).
class JsonReader {
 public:
  JsonReader(const Json& j, std::string path) : j_(j), path_(std::move(path)) {
    if (!j_.is_object()) excaplan::detail::raise("'" + where() + "' must be an object");
  }

  std::string key_path(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  bool has(const std::string& key) const { return j_.contains(key); }

  const Json& at(const std::string& key) const {
    if (!j_.contains(key)) excaplan::detail::raise("missing key '" + key_path(key) + "'");
    return j_.at(key);
  }
  JsonReader object(const std::string& key) const { return JsonReader(at(key), key_path(key)); }

  double number(const std::string& key) const { return as_number(at(key), key_path(key)); }
  bool boolean(const std::string& key) const {
    const Json& v = at(key);
    if (!v.is_boolean()) excaplan::detail::raise("key '" + key_path(key) + "' must be true or false");
    return v.get<bool>();
  }
  std::string string(const std::string& key) const {
    const Json& v = at(key);
    if (!v.is_string()) excaplan::detail::raise("key '" + key_path(key) + "' must be a string");
    return v.get<std::string>();
  }
  /// A list of numbers of the given length (-1: any length).
  Eigen::VectorXd vector(const std::string& key, int size = -1) const {
    return as_vector(at(key), key_path(key), size);
  }
  template <int N>
  Eigen::Matrix<double, N, 1> fixed(const std::string& key) const {
    return vector(key, N);
  }
  /// A list of `rows` lists of `cols` numbers.
  Eigen::MatrixXd matrix(const std::string& key, int rows, int cols) const {
    const Json& v = at(key);
    const std::string p = key_path(key);
    if (!v.is_array() || static_cast<int>(v.size()) != rows)
      excaplan::detail::raise("key '" + p + "' must be a list of " + std::to_string(rows) + " rows");
    Eigen::MatrixXd m(rows, cols);
    for (int i = 0; i < rows; ++i) m.row(i) = as_vector(v[i], p + "[" + std::to_string(i) + "]", cols).transpose();
    return m;
  }

  /// Rejects any key not in `known` (catches typos such as "bucket_widht").
  void only(std::initializer_list<const char*> known) const {
    for (auto it = j_.begin(); it != j_.end(); ++it) {
      bool found = false;
      for (const char* k : known) found = found || it.key() == k;
      if (!found) excaplan::detail::raise("unknown key '" + key_path(it.key()) + "'");
    }
  }

  static double as_number(const Json& v, const std::string& path) {
    if (!v.is_number()) excaplan::detail::raise("key '" + path + "' must be a number");
    const double x = v.get<double>();
    if (!std::isfinite(x)) excaplan::detail::raise("key '" + path + "' must be finite");
    return x;
  }
  static Eigen::VectorXd as_vector(const Json& v, const std::string& path, int size) {
    if (!v.is_array() || (size >= 0 && static_cast<int>(v.size()) != size))
      excaplan::detail::raise("key '" + path + "' must be a list of " +
                    (size >= 0 ? std::to_string(size) + " numbers" : std::string("numbers")));
    Eigen::VectorXd out(v.size());
    for (std::size_t i = 0; i < v.size(); ++i) out(i) = as_number(v[i], path + "[" + std::to_string(i) + "]");
    return out;
  }

 private:
  std::string where() const { return path_.empty() ? "(top level)" : path_; }
  const Json& j_;
  std::string path_;
};

namespace detail {
/// Strips the "excaplan: " prefix of a message, to nest it in another.
inline std::string bare_message(const std::exception& e) {
  std::string m = e.what();
  const std::string prefix = "excaplan: ";
  if (m.compare(0, prefix.size(), prefix) == 0) m.erase(0, prefix.size());
  return m;
}
}  // namespace detail

/// Parses a JSON file; a missing file or a syntax error names the file.
inline Json read_json_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) excaplan::detail::raise("cannot open '" + path + "'");
  Json j = Json::parse(in, nullptr, false);
  if (j.is_discarded()) excaplan::detail::raise("'" + path + "' is not valid JSON");
  return j;
}

template <typename Derived>
Json to_json_array(const Eigen::MatrixBase<Derived>& v) {
  Json a = Json::array();
  if (v.cols() == 1) {
    for (Eigen::Index i = 0; i < v.size(); ++i) a.push_back(v(i));
  } else {
    for (Eigen::Index r = 0; r < v.rows(); ++r) {
      Json row = Json::array();
      for (Eigen::Index c = 0; c < v.cols(); ++c) row.push_back(v(r, c));
      a.push_back(row);
    }
  }
  return a;
}

}  // namespace excaplan::io
