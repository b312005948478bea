#pragma once
// Helpers shared by the files of the materials module (materials.hpp):
//   materials.cpp         eqs. 1–5 and the rows of Table 1, the names of sources and roles
//   material_table.cpp    MaterialTable: the default pair rule, overrides, the pair listing
//   materials_json.cpp    the JSON form of a material set
//   materials_report.cpp  Table 1 against its eqs. 1–5 (format_table1_comparison)
// Not a public header: only these files include it.
#include <cmath>
#include <cstdio>
#include <string>

#include "core/engine/contact_params.hpp"

namespace pilebed::matparts {

// A number in a message, "null" for NaN (a field that is not applicable).
inline std::string value_text(double v) {
  if (std::isnan(v)) return "null";
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.10g", v);
  return buf;
}

inline bool finite_positive(double v) { return std::isfinite(v) && v > 0; }

// s padded with spaces to width w, on the left (right-aligned) or on the right.
inline std::string pad(const std::string& s, std::size_t w, bool right) {
  if (s.size() >= w) return s;
  return right ? std::string(w - s.size(), ' ') + s : s + std::string(w - s.size(), ' ');
}

// InputError naming file and "<prefix>.<field>" for a contact parameter out of its range.
void check_params(const ContactParams& p, const std::string& file, const std::string& prefix);

}  // namespace pilebed::matparts
