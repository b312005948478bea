#include "core/io/ensemble.hpp"

#include <charconv>
#include <cmath>
#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/base/stats.hpp"

namespace pilebed {
namespace {

std::optional<double> real(const Table::Cell& c) {
  if (!c.text) return std::nullopt;
  double x = 0;
  const auto r = std::from_chars(c.text->data(), c.text->data() + c.text->size(), x);
  if (r.ec != std::errc() || r.ptr != c.text->data() + c.text->size() || !std::isfinite(x)) return std::nullopt;
  return x;
}

Table::Cell number(double x) {
  if (!std::isfinite(x)) return {};
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, x);
  return Table::Cell{std::string(buf, r.ptr), true};
}

Table::Cell text(const std::string& s) { return Table::Cell{s, false}; }

// Samples of one quantity in bed order, with the seeds of their beds.
struct Samples {
  std::vector<double> values;
  std::string seeds;
  void add(double v, const std::optional<std::string>& seed) {
    values.push_back(v);
    if (!seeds.empty()) seeds += ',';
    seeds += seed.value_or("?");
  }
};

void append_summary(std::vector<Table::Cell>& row, const Samples& s) {
  const Summary m = summarize(s.values);
  row.push_back(number(static_cast<double>(m.n)));
  row.push_back(text(s.seeds));
  row.push_back(number(m.mean));
  row.push_back(number(m.sd));
  row.push_back(number(m.ci_low));
  row.push_back(number(m.ci_high));
}

}  // namespace

Table ensemble_table2(const Index& index) {
  const Table raw = index.query(
      "SELECT t.scale, t.case_name, b.seed, t.R_t, t.R_p, t.R_s, t.R_p / t.R_t, t.R_t_ratio"
      " FROM table2 t JOIN runs b ON b.run_id = t.bed_run_id"
      " ORDER BY t.scale, " + std::string(kTable2CaseOrder) + ", t.bed_run_id");
  static const char* quantities[] = {"R_t", "R_p", "R_s", "R_p_over_R_t", "R_t_ratio"};
  // (scale, case) in the order the query gives them; the samples of each quantity in bed order.
  std::vector<std::pair<std::string, std::string>> keys;
  std::map<std::pair<std::string, std::string>, std::vector<Samples>> groups;
  for (const auto& r : raw.rows) {
    const std::pair<std::string, std::string> key{r[0].text.value_or(""), r[1].text.value_or("")};
    auto [it, fresh] = groups.try_emplace(key, std::vector<Samples>(5));
    if (fresh) keys.push_back(key);
    for (std::size_t q = 0; q < 5; ++q)
      if (const auto v = real(r[3 + q])) it->second[q].add(*v, r[2].text);
  }
  Table t;
  t.columns = {"scale", "case_name", "quantity", "beds", "seeds", "mean", "sd", "ci95_low", "ci95_high"};
  for (const auto& key : keys) {
    for (std::size_t q = 0; q < 5; ++q) {
      std::vector<Table::Cell> row{text(key.first), text(key.second), text(quantities[q])};
      append_summary(row, groups[key][q]);
      t.rows.push_back(std::move(row));
    }
  }
  return t;
}

Table ensemble_ratios(const Index& index) {
  const Table raw = index.query(
      "SELECT g.scale, b.seed, g.three_open_R_p_plus_R_s_ratio, g.three_closed_R_p_plus_R_s_ratio,"
      " g.three_open_R_t_ratio, g.three_closed_R_t_ratio"
      " FROM group_ratios g JOIN runs b ON b.run_id = g.bed_run_id ORDER BY g.scale, g.bed_run_id");
  static const char* quantities[] = {"three_open_R_p_plus_R_s_ratio", "three_closed_R_p_plus_R_s_ratio",
                                     "open_minus_closed_R_p_plus_R_s_ratio", "three_open_R_t_ratio",
                                     "three_closed_R_t_ratio", "open_minus_closed_R_t_ratio"};
  std::vector<std::string> scales;
  std::map<std::string, std::vector<Samples>> groups;
  for (const auto& r : raw.rows) {
    const std::string scale = r[0].text.value_or("");
    auto [it, fresh] = groups.try_emplace(scale, std::vector<Samples>(6));
    if (fresh) scales.push_back(scale);
    for (int sum = 0; sum < 2; ++sum) {  // R_p + R_s, then the full R_t
      const auto open = real(r[2 + 2 * sum]), closed = real(r[3 + 2 * sum]);
      auto& s = it->second;
      if (open) s[3 * sum].add(*open, r[1].text);
      if (closed) s[3 * sum + 1].add(*closed, r[1].text);
      if (open && closed) s[3 * sum + 2].add(*open - *closed, r[1].text);  // paired: the same bed
    }
  }
  Table t;
  t.columns = {"scale", "quantity", "beds", "seeds", "mean", "sd", "ci95_low", "ci95_high"};
  for (const auto& scale : scales) {
    for (std::size_t q = 0; q < 6; ++q) {
      std::vector<Table::Cell> row{text(scale), text(quantities[q])};
      append_summary(row, groups[scale][q]);
      t.rows.push_back(std::move(row));
    }
  }
  return t;
}

}  // namespace pilebed
