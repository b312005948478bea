#include "core/model/outline.hpp"

#include "core/base/format.hpp"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <fstream>
#include <map>
#include <numbers>
#include <sstream>

#include <nlohmann/json.hpp>

#include "core/base/error.hpp"
#include "core/model/json_read.hpp"

namespace pilebed {
namespace {

using Vec = Eigen::Vector2d;

double cross(const Vec& a, const Vec& b) { return a.x() * b.y() - a.y() * b.x(); }

std::string trim(std::string_view s) {
  std::size_t b = 0, e = s.size();
  while (b < e && (s[b] == ' ' || s[b] == '\t' || s[b] == '\r')) ++b;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t' || s[e - 1] == '\r')) --e;
  return std::string(s.substr(b, e - b));
}

std::string lower(std::string s) {
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

// Readers accept what a polygon export commonly writes: the first vertex
// repeated at the end, and repeated consecutive vertices (zero-length edges).
// Both are dropped here rather than refused, since they carry no geometry.
void drop_repeats(Outline& o) {
  auto& p = o.pts;
  p.erase(std::unique(p.begin(), p.end()), p.end());
  while (p.size() > 1 && p.front() == p.back()) p.pop_back();
}

// The polygon formulas below are evaluated on vertices shifted by their mean:
// outlines in pixel or metre coordinates far from the origin would otherwise
// lose digits to cancellation in the cross products.
Vec vertex_mean(const std::vector<Vec>& pts) {
  Vec m = Vec::Zero();
  for (const Vec& p : pts) m += p;
  return pts.empty() ? m : Vec(m / static_cast<double>(pts.size()));
}

int orient(const Vec& a, const Vec& b, const Vec& c) {
  const double v = cross(b - a, c - a);
  return (v > 0) - (v < 0);
}

bool on_segment(const Vec& a, const Vec& b, const Vec& p) {
  return std::min(a.x(), b.x()) <= p.x() && p.x() <= std::max(a.x(), b.x()) &&
         std::min(a.y(), b.y()) <= p.y() && p.y() <= std::max(a.y(), b.y());
}

// Closed segments ab and cd share at least one point.
bool segments_touch(const Vec& a, const Vec& b, const Vec& c, const Vec& d) {
  const int o1 = orient(a, b, c), o2 = orient(a, b, d), o3 = orient(c, d, a), o4 = orient(c, d, b);
  if (o1 != o2 && o3 != o4) return true;
  if (o1 == 0 && on_segment(a, b, c)) return true;
  if (o2 == 0 && on_segment(a, b, d)) return true;
  if (o3 == 0 && on_segment(c, d, a)) return true;
  if (o4 == 0 && on_segment(c, d, b)) return true;
  return false;
}


}  // namespace

// --- keyed randomness ------------------------------------------------------

std::uint64_t mix_seed(std::uint64_t seed, std::uint64_t index) {
  // Two rounds of the splitmix64 finaliser: (seed, k) and (seed, k+1) give
  // unrelated mt19937_64 states, which seeding with seed + k would not.
  auto fin = [](std::uint64_t z) {
    z += 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  };
  return fin(fin(seed) ^ index);
}

double uniform01(std::mt19937_64& g) { return static_cast<double>(g() >> 11) * 0x1.0p-53; }

double standard_normal(std::mt19937_64& g) {
  const double u1 = 1.0 - uniform01(g);  // (0, 1]: log is finite
  const double u2 = uniform01(g);
  return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
}

// --- polygon properties ------------------------------------------------------

double signed_area(const std::vector<Vec>& pts) {
  const std::size_t n = pts.size();
  if (n < 3) return 0.0;
  const Vec m = vertex_mean(pts);
  double s = 0;
  for (std::size_t i = 0; i < n; ++i) s += cross(pts[i] - m, pts[(i + 1) % n] - m);
  return 0.5 * s;
}

double polygon_area(const std::vector<Vec>& pts) { return std::abs(signed_area(pts)); }

Vec polygon_centroid(const std::vector<Vec>& pts) {
  const std::size_t n = pts.size();
  const Vec m = vertex_mean(pts);
  double a2 = 0;
  Vec s = Vec::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    const Vec p = pts[i] - m, q = pts[(i + 1) % n] - m;
    const double c = cross(p, q);
    a2 += c;
    s += c * (p + q);
  }
  if (a2 == 0) return m;
  return m + s / (3.0 * a2);
}

SecondMoments polygon_second_moments(const std::vector<Vec>& pts) {
  const std::size_t n = pts.size();
  const Vec g = polygon_centroid(pts);
  double sxx = 0, syy = 0, sxy = 0, a2 = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec p = pts[i] - g, q = pts[(i + 1) % n] - g;
    const double c = cross(p, q);
    a2 += c;
    sxx += c * (p.x() * p.x() + p.x() * q.x() + q.x() * q.x());
    syy += c * (p.y() * p.y() + p.y() * q.y() + q.y() * q.y());
    sxy += c * (p.x() * q.y() + 2.0 * p.x() * p.y() + 2.0 * q.x() * q.y() + q.x() * p.y());
  }
  const double sgn = a2 < 0 ? -1.0 : 1.0;
  return {sgn * sxx / 12.0, sgn * syy / 12.0, sgn * sxy / 24.0};
}

double polygon_polar_moment(const std::vector<Vec>& pts) {
  const SecondMoments m = polygon_second_moments(pts);
  return m.sxx + m.syy;
}

bool polygon_is_simple(const std::vector<Vec>& pts) {
  const std::size_t n = pts.size();
  if (n < 3) return false;
  for (std::size_t i = 0; i < n; ++i) {
    const Vec& a = pts[i];
    const Vec& b = pts[(i + 1) % n];
    if (a == b) return false;
    // Adjacent edges share a vertex by construction; they must not fold back
    // onto each other (a spike of zero width).
    const Vec& c = pts[(i + 2) % n];
    if (orient(a, b, c) == 0 && (b - a).dot(c - b) < 0) return false;
    for (std::size_t j = i + 2; j < n; ++j) {
      if (i == 0 && j == n - 1) continue;  // edges n-1 and 0 are adjacent
      if (segments_touch(a, b, pts[j], pts[(j + 1) % n])) return false;
    }
  }
  return true;
}

void validate_outline(const Outline& o, const std::string& name, const std::string& field) {
  for (std::size_t i = 0; i < o.pts.size(); ++i)
    if (!std::isfinite(o.pts[i].x()) || !std::isfinite(o.pts[i].y()))
      throw InputError(name, field + ", vertex " + std::to_string(i), "finite coordinates",
                       shortest(o.pts[i].x()) + "," + shortest(o.pts[i].y()));
  if (o.pts.size() < 3)
    throw InputError(name, field, "at least 3 distinct vertices", std::to_string(o.pts.size()));
  // Zero area relative to the bounding box: collinear points or a sliver that
  // no fit can be normalised by.
  Vec lo = o.pts[0], hi = o.pts[0];
  for (const Vec& p : o.pts) lo = lo.cwiseMin(p), hi = hi.cwiseMax(p);
  const double box = (hi - lo).prod();
  const double a = polygon_area(o.pts);
  if (!(a > 1e-12 * box) || box == 0)
    throw InputError(name, field, "a polygon of non-zero area", "area " + shortest(a));
  for (std::size_t i = 0; i < o.pts.size(); ++i)
    if (o.pts[i] == o.pts[(i + 1) % o.pts.size()])
      throw InputError(name, field + ", vertex " + std::to_string((i + 1) % o.pts.size()),
                       "distinct consecutive vertices (the closing vertex not repeated)",
                       "a repeat of vertex " + std::to_string(i));
  if (!polygon_is_simple(o.pts))
    throw InputError(name, field, "a simple polygon (no self-intersection)",
                     "crossing or touching edges");
}

// --- readers ---------------------------------------------------------------

std::vector<Outline> read_outlines_csv(std::istream& in, const std::string& name) {
  std::vector<Outline> out;
  std::vector<std::pair<long, long>> lines;  // first and last line of each grain
  std::map<std::string, std::size_t> seen;
  std::string raw;
  long lineno = 0;
  bool header = false;
  auto parse_num = [&](const std::string& s, const char* col) {
    double v = 0;
    const char* b = s.data();
    const char* e = b + s.size();
    if (!s.empty() && *b == '+') ++b;  // from_chars refuses a leading '+'
    auto [ptr, ec] = std::from_chars(b, e, v);
    if (ec != std::errc() || ptr != e || s.empty())
      throw InputError(name, "line " + std::to_string(lineno) + ", column " + col, "a number",
                       "'" + s + "'");
    if (!std::isfinite(v))
      throw InputError(name, "line " + std::to_string(lineno) + ", column " + col,
                       "a finite number", "'" + s + "'");
    return v;
  };
  while (std::getline(in, raw)) {
    ++lineno;
    if (lineno == 1 && raw.size() >= 3 && raw.compare(0, 3, "\xEF\xBB\xBF") == 0) raw.erase(0, 3);
    const std::string line = trim(raw);
    if (line.empty()) continue;
    std::vector<std::string> f;
    std::size_t start = 0;
    for (;;) {
      const std::size_t comma = line.find(',', start);
      f.push_back(trim(std::string_view(line).substr(start, comma - start)));
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
    if (!header) {
      if (f.size() != 3 || lower(f[0]) != "grain" || lower(f[1]) != "x" || lower(f[2]) != "y")
        throw InputError(name, "line " + std::to_string(lineno) + " (header)",
                         "the columns grain,x,y", "'" + line + "'");
      header = true;
      continue;
    }
    if (f.size() != 3)
      throw InputError(name, "line " + std::to_string(lineno), "3 columns grain,x,y",
                       std::to_string(f.size()) + " columns");
    if (f[0].empty())
      throw InputError(name, "line " + std::to_string(lineno) + ", column grain", "a grain id",
                       "an empty field");
    const double x = parse_num(f[1], "x");
    const double y = parse_num(f[2], "y");
    if (out.empty() || out.back().id != f[0]) {
      if (seen.count(f[0]))
        throw InputError(name, "line " + std::to_string(lineno) + ", column grain",
                         "the rows of grain '" + f[0] + "' to be contiguous",
                         "it resumes after other grains");
      seen[f[0]] = out.size();
      out.push_back(Outline{{}, f[0]});
      lines.push_back({lineno, lineno});
    }
    out.back().pts.emplace_back(x, y);
    lines.back().second = lineno;
  }
  if (!header) throw InputError(name, "line 1 (header)", "the columns grain,x,y", "an empty file");
  if (out.empty()) throw InputError(name, "rows", "at least one grain", "only a header");
  for (std::size_t k = 0; k < out.size(); ++k) {
    drop_repeats(out[k]);
    validate_outline(out[k], name,
                     "grain '" + out[k].id + "' (lines " + std::to_string(lines[k].first) + "-" +
                         std::to_string(lines[k].second) + ")");
  }
  return out;
}

std::vector<Outline> read_outlines_json(std::istream& in, const std::string& name) {
  using nlohmann::json;
  std::stringstream buf;
  buf << in.rdbuf();
  const std::string text = buf.str();
  json doc;
  try {
    doc = parse_json(text, name, "JSON");
  } catch (const json::parse_error& e) {
    // nlohmann reports a byte offset; a line number is what an editor needs.
    const std::size_t at = std::min<std::size_t>(e.byte, text.size());
    const long line = 1 + static_cast<long>(std::count(text.begin(), text.begin() + at, '\n'));
    throw InputError(name, "line " + std::to_string(line), "valid JSON", e.what());
  } catch (const json::exception& e) {  // a number out of range (1e999)
    throw InputError(name, "JSON", "numbers a double can hold", e.what());
  }
  if (!doc.is_object() || !doc.contains("grains"))
    throw InputError(name, "grains", "an object with a \"grains\" array",
                     doc.is_object() ? "no \"grains\" member" : std::string(doc.type_name()));
  const json& grains = doc["grains"];
  if (!grains.is_array()) throw InputError(name, "grains", "an array", grains.type_name());
  if (grains.empty()) throw InputError(name, "grains", "at least one grain", "an empty array");
  std::vector<Outline> out;
  std::map<std::string, std::size_t> seen;
  for (std::size_t k = 0; k < grains.size(); ++k) {
    const std::string path = "grains[" + std::to_string(k) + "]";
    const json& g = grains[k];
    if (!g.is_object()) throw InputError(name, path, "an object", g.type_name());
    Outline o;
    if (!g.contains("id")) {
      o.id = std::to_string(k);
    } else if (g["id"].is_string()) {
      o.id = g["id"].get<std::string>();
    } else if (g["id"].is_number_integer()) {
      o.id = std::to_string(g["id"].get<long long>());
    } else {
      throw InputError(name, path + ".id", "a string or an integer", g["id"].dump());
    }
    if (o.id.empty()) throw InputError(name, path + ".id", "a non-empty id", "\"\"");
    if (seen.count(o.id))
      throw InputError(name, path + ".id", "a unique grain id",
                       "'" + o.id + "' repeats grains[" + std::to_string(seen[o.id]) + "]");
    seen[o.id] = k;
    if (!g.contains("points")) throw InputError(name, path + ".points", "an array of [x,y]", "nothing");
    const json& pts = g["points"];
    if (!pts.is_array()) throw InputError(name, path + ".points", "an array of [x,y]", pts.type_name());
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const std::string pp = path + ".points[" + std::to_string(i) + "]";
      const json& p = pts[i];
      if (!p.is_array() || p.size() != 2 || !p[0].is_number() || !p[1].is_number())
        throw InputError(name, pp, "a pair of numbers [x,y]", p.dump());
      const double x = p[0].get<double>(), y = p[1].get<double>();
      if (!std::isfinite(x) || !std::isfinite(y))
        throw InputError(name, pp, "finite coordinates", p.dump());
      o.pts.emplace_back(x, y);
    }
    drop_repeats(o);
    validate_outline(o, name, path + " (id '" + o.id + "')");
    out.push_back(std::move(o));
  }
  return out;
}

std::vector<Outline> read_outlines(const std::string& path) {
  const auto dot = path.find_last_of('.');
  const std::string ext = dot == std::string::npos ? "" : lower(path.substr(dot));
  if (ext != ".csv" && ext != ".json")
    throw InputError(path, "file name", "a .csv or .json outline file", "'" + ext + "'");
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path, "file", "a readable outline file", "cannot open");
  return ext == ".csv" ? read_outlines_csv(f, path) : read_outlines_json(f, path);
}

// --- spectrum ----------------------------------------------------------------

std::vector<double> radial_spectrum(const Outline& o, const Vec& center, int nmax, int samples) {
  const std::size_t n = o.pts.size();
  std::vector<double> r(static_cast<std::size_t>(samples), 0.0);
  for (int j = 0; j < samples; ++j) {
    const double th = 2.0 * std::numbers::pi * j / samples;
    const Vec u(std::cos(th), std::sin(th));
    double best = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const Vec p = o.pts[i] - center, e = o.pts[(i + 1) % n] - o.pts[i];
      const double den = cross(u, e);
      if (den == 0) continue;
      const double s = cross(u, p) / -den;  // p + s e on the ray line
      const double t = cross(p, e) / -den;  // distance along u
      if (s >= 0 && s <= 1 && t > best) best = t;
    }
    r[static_cast<std::size_t>(j)] = best;
  }
  std::vector<double> d(static_cast<std::size_t>(nmax) + 1, 0.0);
  double c0 = 0;
  for (double v : r) c0 += v;
  c0 /= samples;
  d[0] = 1.0;
  for (int m = 1; m <= nmax; ++m) {
    double re = 0, im = 0;
    for (int j = 0; j < samples; ++j) {
      const double th = 2.0 * std::numbers::pi * m * j / samples;
      re += r[static_cast<std::size_t>(j)] * std::cos(th);
      im -= r[static_cast<std::size_t>(j)] * std::sin(th);
    }
    d[static_cast<std::size_t>(m)] = 2.0 * std::hypot(re, im) / samples / c0;
  }
  return d;
}

// --- generator ---------------------------------------------------------------

std::vector<double> mean_amplitudes(const OutlineGenSpec& spec) {
  if (spec.max_harmonic < 2) throw InputError("outline generator", "max_harmonic", ">= 2",
                                              std::to_string(spec.max_harmonic));
  std::vector<double> d(static_cast<std::size_t>(spec.max_harmonic) + 1, 0.0);
  for (int n = 2; n <= spec.max_harmonic; ++n) d[n] = spec.d2 * std::pow(n / 2.0, -spec.decay);
  // The three measured anchors override the law where they exist; with the
  // defaults the law gives D3 = 0.0717 and D8 = 0.0111, within 4% and 8% of
  // the measured values, so the spectrum stays smooth.
  d[2] = spec.d2;
  if (spec.max_harmonic >= 3) d[3] = spec.d3;
  if (spec.max_harmonic >= 8) d[8] = spec.d8;
  return d;
}

namespace {

void check_spec(const OutlineGenSpec& s) {
  const std::string f = "outline generator";
  if (s.count < 0) throw InputError(f, "count", ">= 0", std::to_string(s.count));
  if (s.vertices < 8) throw InputError(f, "vertices", ">= 8", std::to_string(s.vertices));
  if (2 * s.max_harmonic >= s.vertices)
    throw InputError(f, "max_harmonic", "< vertices/2 (so the polygon resolves every harmonic)",
                     std::to_string(s.max_harmonic));
  if (!(s.r0 > 0)) throw InputError(f, "r0", "> 0", shortest(s.r0));
  if (!(s.d2 >= 0) || !(s.d3 >= 0) || !(s.d8 >= 0))
    throw InputError(f, "d2/d3/d8", ">= 0", shortest(s.d2) + "/" + shortest(s.d3) + "/" +
                                                 shortest(s.d8));
  if (!(s.spread >= 0) || !(s.spread < 2)) throw InputError(f, "spread", "in [0, 2)", shortest(s.spread));
  if (!std::isfinite(s.decay)) throw InputError(f, "decay", "a finite number", shortest(s.decay));
}

double radius_at(const OutlineHarmonics& h, double th) {
  double r = 1.0;
  for (std::size_t n = 2; n < h.amplitude.size(); ++n)
    r += h.amplitude[n] * std::cos(static_cast<double>(n) * th + h.phase[n]);
  return r;
}

}  // namespace

OutlineHarmonics draw_harmonics(const OutlineGenSpec& spec, int k) {
  check_spec(spec);
  const std::vector<double> mean = mean_amplitudes(spec);
  std::mt19937_64 g(mix_seed(spec.seed, static_cast<std::uint64_t>(k)));
  OutlineHarmonics h;
  h.amplitude.assign(mean.size(), 0.0);
  h.phase.assign(mean.size(), 0.0);
  constexpr int kCheck = 2048;
  for (int attempt = 0; attempt < 1000; ++attempt) {
    for (std::size_t n = 2; n < mean.size(); ++n) {
      // Log-normal factor with E = 1: exp(σξ − σ²/2).
      const double f = std::exp(spec.spread * standard_normal(g) - 0.5 * spec.spread * spec.spread);
      h.amplitude[n] = mean[n] * f;
      h.phase[n] = 2.0 * std::numbers::pi * uniform01(g);
    }
    double rmin = 1e300;
    for (int j = 0; j < kCheck; ++j) rmin = std::min(rmin, radius_at(h, 2.0 * std::numbers::pi * j / kCheck));
    if (rmin >= 0.25) return h;
  }
  throw InputError("outline generator", "d2..dN", "amplitudes that keep r(θ) > r0/4",
                   "no acceptable draw in 1000 tries");
}

Outline generate_outline(const OutlineGenSpec& spec, int k) {
  const OutlineHarmonics h = draw_harmonics(spec, k);
  Outline o;
  o.id = "gen" + std::to_string(k);
  o.pts.reserve(static_cast<std::size_t>(spec.vertices));
  for (int j = 0; j < spec.vertices; ++j) {
    const double th = 2.0 * std::numbers::pi * j / spec.vertices;
    const double r = spec.r0 * radius_at(h, th);
    o.pts.emplace_back(r * std::cos(th), r * std::sin(th));
  }
  return o;
}

std::vector<Outline> generate_outlines(const OutlineGenSpec& spec) {
  check_spec(spec);
  std::vector<Outline> out;
  out.reserve(static_cast<std::size_t>(spec.count));
  for (int k = 0; k < spec.count; ++k) out.push_back(generate_outline(spec, k));
  return out;
}

}  // namespace pilebed
