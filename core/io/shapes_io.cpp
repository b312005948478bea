#include "core/io/shapes_io.hpp"

#include "core/base/format.hpp"

#include <cmath>
#include <cstdint>
#include <sstream>

#include "core/base/error.hpp"
#include "core/io/h5.hpp"
#include "pilebed/version.hpp"

// Layout: results_schema/shapes.md. Per-grain data is stored column-wise (one
// dataset per quantity, row k = grain k) rather than as a compound type: the
// h5 wrapper has no compound types on purpose, and columns are what h5py,
// pandas and a figure script want to read anyway.
//
// Variable-length per-grain data (grain ids, outline vertices) is stored as
// one concatenated dataset plus an [N+1] offset column (CSR style): grain k
// owns rows offset[k] .. offset[k+1]-1. Grain ids are UTF-8 bytes rather than
// an HDF5 string array because the wrapper reads only scalar strings, and a
// byte column round-trips any id (quotes, commas, newlines from JSON) exactly.

namespace pilebed {
namespace {

using h5::Group;
using h5::kAny;
using h5::Shape;

constexpr const char* kQualityNames[] = {"iou",           "iou_one_disc",       "area_error",
                                         "centroid_offset", "polar_moment_error", "radius_ratio",
                                         "spacing_ratio", "element_sum_excess"};
constexpr std::size_t kQualityCount = sizeof kQualityNames / sizeof kQualityNames[0];

// The FitQuality members in kQualityNames order; the static_assert keeps the
// two lists from drifting apart when FitQuality grows.
static_assert(sizeof(FitQuality) == kQualityCount * sizeof(double),
              "FitQuality changed: update kQualityNames, quality_member, results_schema/shapes.md and the version");
template <class Q>  // FitQuality or const FitQuality
auto& quality_member(Q& q, std::size_t i) {
  decltype(&q.iou) m[] = {&q.iou,          &q.iou_one_disc,  &q.area_error,   &q.centroid_offset,
                          &q.polar_moment_error, &q.radius_ratio, &q.spacing_ratio, &q.element_sum_excess};
  return *m[i];
}

std::int64_t i64(std::size_t n) { return static_cast<std::int64_t>(n); }


std::string dataset_path(const Group& g, const std::string& name) {
  return g.path() == "/" ? "/" + name : g.path() + "/" + name;
}

// "[k][j]" for element `i` of a row-major dataset whose rows hold `width` values.
std::string index_str(std::size_t i, std::size_t width) {
  if (width == 1) return "[" + std::to_string(i) + "]";
  return "[" + std::to_string(i / width) + "][" + std::to_string(i % width) + "]";
}

std::string index_str3(std::size_t i) {  // [N][2][2]
  return "[" + std::to_string(i / 4) + "][" + std::to_string(i / 2 % 2) + "][" + std::to_string(i % 2) + "]";
}

void require_finite(const Group& g, const std::string& name, const std::vector<double>& v, std::size_t width) {
  for (std::size_t i = 0; i < v.size(); ++i)
    if (!std::isfinite(v[i]))
      throw InputError(g.file(), dataset_path(g, name) + index_str(i, width), "a finite number", shortest(v[i]));
}

void require_positive(const Group& g, const std::string& name, const std::vector<double>& v, std::size_t width) {
  for (std::size_t i = 0; i < v.size(); ++i)
    if (!(std::isfinite(v[i]) && v[i] > 0))
      throw InputError(g.file(), dataset_path(g, name) + index_str(i, width), "a finite number > 0", shortest(v[i]));
}

// A CSR offset column: [N+1], starting at 0, non-decreasing (increasing by at
// least `min_step`), ending at the length of the data it indexes.
std::vector<std::int64_t> read_offsets(const Group& g, const std::string& name, std::int64_t n,
                                       std::int64_t data_len, std::int64_t min_step, const std::string& data_name) {
  const std::vector<std::int64_t> off = g.read<std::int64_t>(name, Shape{n + 1});
  const std::string p = dataset_path(g, name);
  if (off[0] != 0) throw InputError(g.file(), p + "[0]", "0", std::to_string(off[0]));
  for (std::int64_t k = 0; k < n; ++k)
    if (off[k + 1] - off[k] < min_step)
      throw InputError(g.file(), p + "[" + std::to_string(k + 1) + "]",
                       "at least " + std::to_string(off[k] + min_step) + " (offsets increase by >= " +
                           std::to_string(min_step) + ")",
                       std::to_string(off[k + 1]));
  if (off[n] != data_len)
    throw InputError(g.file(), p + "[" + std::to_string(n) + "]",
                     "the length of " + dataset_path(g, data_name) + " (" + std::to_string(data_len) + ")",
                     std::to_string(off[n]));
  return off;
}

// ---- root attributes ---------------------------------------------------------------------------------

Provenance read_header(const h5::File& f, const std::string& path, h5::Seal seal) {
  if (!f.has_attr("file_type"))
    throw InputError(path, "/@file_type", "\"" + std::string(kShapesFileType) + "\"",
                     "no such attribute (an HDF5 file, but not a pilebed file)");
  Provenance p;
  p.file_type = f.read_attr_string("file_type");
  if (p.file_type != kShapesFileType)
    throw InputError(path, "/@file_type", "\"" + std::string(kShapesFileType) + "\" (a shapes.h5 from pilebed-fit)",
                     "\"" + p.file_type + "\"");
  p.schema_version = f.read_attr<std::int32_t>("schema_version");
  if (p.schema_version > kShapesSchemaVersion)
    throw InputError(path, "/@schema_version", "at most " + std::to_string(kShapesSchemaVersion),
                     std::to_string(p.schema_version) + " (written by a newer pilebed: use that version to read it)");
  if (p.schema_version < kShapesSchemaVersion)
    throw InputError(path, "/@schema_version", std::to_string(kShapesSchemaVersion),
                     std::to_string(p.schema_version) +
                         (p.schema_version == 1 ? " (written before content digests: run pilebed-fit again)" : ""));
  if (seal != h5::Seal::intact)
    throw InputError(path, "file seal", "the seal pilebed writes in the first 4 KiB of every shapes file",
                     "none: the file was not written by pilebed, or its first bytes were overwritten");
  // Every object against its content digest before anything else is read (results_schema/shapes.md).
  h5::verify_tree(f);
  p.program_version = f.read_attr_string("program_version");
  p.git_revision = f.read_attr_string("git_revision");
  p.stage = f.read_attr_string("stage");
  p.created = f.read_attr_string("created");
  p.seed = f.read_attr<std::uint64_t>("seed");
  p.threads = f.read_attr<std::int32_t>("threads");
  return p;
}

// ---- templates -----------------------------------------------------------------------------------------

struct TemplateColumns {
  std::int64_t n = 0;
  std::vector<double> offset, radius;
};

TemplateColumns read_template_columns(const h5::File& f) {
  const Group g = f.open_group("templates");
  TemplateColumns t;
  Shape got;
  t.radius = g.read<double>("radius", Shape{kAny, 2}, &got);
  t.n = got[0];
  if (t.n < 1) throw InputError(g.file(), dataset_path(g, "radius"), "at least one grain", "shape " + h5::shape_str(got));
  t.offset = g.read<double>("offset", Shape{t.n, 2, 2});
  require_positive(g, "radius", t.radius, 2);
  for (std::size_t i = 0; i < t.offset.size(); ++i)
    if (!std::isfinite(t.offset[i]))
      throw InputError(g.file(), dataset_path(g, "offset") + index_str3(i), "a finite number", shortest(t.offset[i]));
  return t;
}

std::vector<TwoDiscTemplate> to_templates(const TemplateColumns& t) {
  std::vector<TwoDiscTemplate> out(static_cast<std::size_t>(t.n));
  for (std::size_t k = 0; k < out.size(); ++k)
    for (int e = 0; e < 2; ++e) {
      out[k].offset[e] = Eigen::Vector2d(t.offset[4 * k + 2 * e], t.offset[4 * k + 2 * e + 1]);
      out[k].radius[e] = t.radius[2 * k + e];
    }
  return out;
}

// ---- the groups of a shapes file, written (write_shapes) and read (read_shapes) --------------------------

// A shape set that can be stored: one outline per fit, with the same ids, and one seed.
void check_storable(const std::string& path, const ShapeSet& set) {
  const std::size_t n = set.fits.size();
  if (n == 0) throw Error(path + ": a shape set needs at least one grain");
  if (set.outlines.size() != n)
    throw Error(path + ": " + std::to_string(n) + " fits but " + std::to_string(set.outlines.size()) +
                " outlines (one outline per fit is stored)");
  for (std::size_t k = 0; k < n; ++k) {
    if (set.outlines[k].id != set.fits[k].id)
      throw Error(path + ": grain " + std::to_string(k) + ": outline id '" + set.outlines[k].id + "' but fit id '" +
                  set.fits[k].id + "'");
    if (set.outlines[k].pts.size() < 3)
      throw Error(path + ": grain " + std::to_string(k) + ": an outline needs at least 3 vertices");
  }
  if (set.options.seed != set.provenance.seed)
    throw Error(path + ": fit seed " + std::to_string(set.options.seed) + " differs from the provenance seed " +
                std::to_string(set.provenance.seed) + " (the file stores one)");
}

// The root attributes: what the file is and where it comes from.
void write_shapes_header(const h5::File& f, const ShapeSet& set) {
  const Provenance& p = set.provenance;
  f.write_attr("file_type", std::string(kShapesFileType));
  f.write_attr("schema_version", std::int32_t{kShapesSchemaVersion});
  f.write_attr("program_version", p.program_version.empty() ? std::string(kProgramVersion) : p.program_version);
  f.write_attr("git_revision", p.git_revision.empty() ? std::string(kGitRevision) : p.git_revision);
  f.write_attr("stage", p.stage.empty() ? std::string("fit") : p.stage);
  f.write_attr("created", p.created.empty() ? iso8601_utc_now() : p.created);
  f.write_attr("seed", std::uint64_t{p.seed});
  f.write_attr("threads", std::int32_t{p.threads});
  f.write_attr("source", set.source);
  f.write_attr("source_digest", set.source_digest);
}

// The fitted templates: element offsets and radii at unit size.
void write_templates(const h5::File& f, const ShapeSet& set) {
  const std::size_t n = set.fits.size();
  const std::int64_t N = i64(n);
  std::vector<double> off(4 * n), rad(2 * n);
  for (std::size_t k = 0; k < n; ++k)
    for (int e = 0; e < 2; ++e) {
      off[4 * k + 2 * e] = set.fits[k].tmpl.offset[e].x();
      off[4 * k + 2 * e + 1] = set.fits[k].tmpl.offset[e].y();
      rad[2 * k + e] = set.fits[k].tmpl.radius[e];
    }
  const Group g = f.create_group("templates");
  g.write("offset", off, Shape{N, 2, 2});
  g.write("radius", rad, Shape{N, 2});
}

// The grain ids, as UTF-8 bytes and offsets.
void write_grains(const h5::File& f, const ShapeSet& set) {
  std::vector<std::uint8_t> bytes;
  std::vector<std::int64_t> off{0};
  for (const ShapeFit& s : set.fits) {
    bytes.insert(bytes.end(), s.id.begin(), s.id.end());
    off.push_back(i64(bytes.size()));
  }
  const Group g = f.create_group("grains");
  g.write("id_utf8", bytes);
  g.write("id_offset", off);
}

// One column per fit-quality measure.
void write_quality(const h5::File& f, const ShapeSet& set) {
  const std::size_t n = set.fits.size();
  const Group g = f.create_group("quality");
  for (std::size_t i = 0; i < kQualityCount; ++i) {
    std::vector<double> col(n);
    for (std::size_t k = 0; k < n; ++k) col[k] = quality_member(set.fits[k].quality, i);
    g.write(kQualityNames[i], col);
  }
}

// The fits in the outline's frame: frame, discs, the one-disc fit, the evaluations.
void write_fit(const h5::File& f, const ShapeSet& set) {
  const std::size_t n = set.fits.size();
  const std::int64_t N = i64(n);
  std::vector<double> fc(2 * n), fa(n), fs(n), dc(4 * n), dr(2 * n), oc(2 * n), orad(n);
  std::vector<std::int64_t> ev(n);
  for (std::size_t k = 0; k < n; ++k) {
    const ShapeFit& s = set.fits[k];
    fc[2 * k] = s.frame.centroid.x(), fc[2 * k + 1] = s.frame.centroid.y();
    fa[k] = s.frame.angle, fs[k] = s.frame.scale;
    for (int e = 0; e < 2; ++e) {
      dc[4 * k + 2 * e] = s.discs[e].c.x(), dc[4 * k + 2 * e + 1] = s.discs[e].c.y();
      dr[2 * k + e] = s.discs[e].r;
    }
    oc[2 * k] = s.one_disc.c.x(), oc[2 * k + 1] = s.one_disc.c.y();
    orad[k] = s.one_disc.r;
    ev[k] = s.evaluations;
  }
  const Group g = f.create_group("fit");
  g.write("frame_centroid", fc, Shape{N, 2});
  g.write("frame_angle", fa);
  g.write("frame_scale", fs);
  g.write("disc_center", dc, Shape{N, 2, 2});
  g.write("disc_radius", dr, Shape{N, 2});
  g.write("one_disc_center", oc, Shape{N, 2});
  g.write("one_disc_radius", orad);
  g.write("evaluations", ev);
}

// The outlines, as points and offsets.
void write_outlines(const h5::File& f, const ShapeSet& set) {
  std::vector<double> pts;
  std::vector<std::int64_t> off{0};
  for (const Outline& o : set.outlines) {
    for (const Eigen::Vector2d& x : o.pts) pts.push_back(x.x()), pts.push_back(x.y());
    off.push_back(i64(pts.size() / 2));
  }
  const Group g = f.create_group("outlines");
  g.write("points", pts, Shape{i64(pts.size() / 2), 2});
  g.write("offset", off);
}

// The fitter's options.
void write_fit_options(const h5::File& f, const ShapeSet& set) {
  const FitOptions& o = set.options;
  const Group g = f.create_group("fit_options");
  g.write_attr("population", std::int32_t{o.population});
  g.write_attr("max_generations", std::int32_t{o.max_generations});
  g.write_attr("restarts", std::int32_t{o.restarts});
  g.write_attr("de_tolerance", o.de_tolerance);
  g.write_attr("polish_rounds", std::int32_t{o.polish_rounds});
  g.write_attr("polish_iterations", std::int32_t{o.polish_iterations});
}

// The outline generator's parameters (only for generated outlines).
void write_generator(const h5::File& f, const ShapeSet& set) {
  if (!set.generator) return;
  const OutlineGenSpec& s = *set.generator;
  const Group g = f.create_group("generator");
  g.write_attr("count", std::int32_t{s.count});
  g.write_attr("vertices", std::int32_t{s.vertices});
  g.write_attr("max_harmonic", std::int32_t{s.max_harmonic});
  g.write_attr("r0", s.r0);
  g.write_attr("d2", s.d2);
  g.write_attr("d3", s.d3);
  g.write_attr("d8", s.d8);
  g.write_attr("decay", s.decay);
  g.write_attr("spread", s.spread);
  g.write_attr("seed", std::uint64_t{s.seed});
}

// The grain ids, into the fits and the outlines.
void read_grains(const h5::File& f, ShapeSet& set) {
  const std::size_t n = set.fits.size();
  const std::int64_t N = i64(n);
  const Group g = f.open_group("grains");
  Shape got;
  const std::vector<std::uint8_t> bytes = g.read<std::uint8_t>("id_utf8", Shape{kAny}, &got);
  const std::vector<std::int64_t> off = read_offsets(g, "id_offset", N, got[0], 0, "id_utf8");
  for (std::size_t k = 0; k < n; ++k) {
    const std::string id(bytes.begin() + off[k], bytes.begin() + off[k + 1]);
    set.fits[k].id = id;
    set.outlines[k].id = id;
  }
}

// The fit-quality columns, each finite.
void read_quality(const h5::File& f, ShapeSet& set) {
  const std::size_t n = set.fits.size();
  const std::int64_t N = i64(n);
  const Group g = f.open_group("quality");
  for (std::size_t i = 0; i < kQualityCount; ++i) {
    const std::vector<double> col = g.read<double>(kQualityNames[i], Shape{N});
    require_finite(g, kQualityNames[i], col, 1);
    for (std::size_t k = 0; k < n; ++k) quality_member(set.fits[k].quality, i) = col[k];
  }
}

// The fits in the outline's frame, each value in its range.
void read_fit(const h5::File& f, ShapeSet& set) {
  const std::size_t n = set.fits.size();
  const std::int64_t N = i64(n);
  const Group g = f.open_group("fit");
  const auto fc = g.read<double>("frame_centroid", Shape{N, 2});
  const auto fa = g.read<double>("frame_angle", Shape{N});
  const auto fs = g.read<double>("frame_scale", Shape{N});
  const auto dc = g.read<double>("disc_center", Shape{N, 2, 2});
  const auto dr = g.read<double>("disc_radius", Shape{N, 2});
  const auto oc = g.read<double>("one_disc_center", Shape{N, 2});
  const auto orad = g.read<double>("one_disc_radius", Shape{N});
  const auto ev = g.read<std::int64_t>("evaluations", Shape{N});
  require_finite(g, "frame_centroid", fc, 2);
  require_finite(g, "frame_angle", fa, 1);
  require_positive(g, "frame_scale", fs, 1);
  for (std::size_t i = 0; i < dc.size(); ++i)
    if (!std::isfinite(dc[i]))
      throw InputError(g.file(), dataset_path(g, "disc_center") + index_str3(i), "a finite number", shortest(dc[i]));
  require_positive(g, "disc_radius", dr, 2);
  require_finite(g, "one_disc_center", oc, 2);
  require_positive(g, "one_disc_radius", orad, 1);
  for (std::size_t k = 0; k < n; ++k) {
    ShapeFit& s = set.fits[k];
    s.frame.centroid = Eigen::Vector2d(fc[2 * k], fc[2 * k + 1]);
    s.frame.angle = fa[k];
    s.frame.scale = fs[k];
    for (int e = 0; e < 2; ++e) {
      s.discs[e].c = Eigen::Vector2d(dc[4 * k + 2 * e], dc[4 * k + 2 * e + 1]);
      s.discs[e].r = dr[2 * k + e];
    }
    s.one_disc.c = Eigen::Vector2d(oc[2 * k], oc[2 * k + 1]);
    s.one_disc.r = orad[k];
    if (ev[k] < 0)
      throw InputError(g.file(), dataset_path(g, "evaluations") + index_str(k, 1), "a count >= 0",
                       std::to_string(ev[k]));
    s.evaluations = ev[k];
  }
}

// The outline points, at least three per grain.
void read_outlines(const h5::File& f, ShapeSet& set) {
  const std::size_t n = set.fits.size();
  const std::int64_t N = i64(n);
  const Group g = f.open_group("outlines");
  Shape got;
  const std::vector<double> pts = g.read<double>("points", Shape{kAny, 2}, &got);
  require_finite(g, "points", pts, 2);
  const std::vector<std::int64_t> off = read_offsets(g, "offset", N, got[0], 3, "points");
  for (std::size_t k = 0; k < n; ++k)
    for (std::int64_t i = off[k]; i < off[k + 1]; ++i)
      set.outlines[k].pts.emplace_back(pts[2 * i], pts[2 * i + 1]);
}

// The fitter's options (the seed is the file's).
void read_fit_options(const h5::File& f, ShapeSet& set) {
  const Group g = f.open_group("fit_options");
  FitOptions& o = set.options;
  o.seed = set.provenance.seed;
  o.population = g.read_attr<std::int32_t>("population");
  o.max_generations = g.read_attr<std::int32_t>("max_generations");
  o.restarts = g.read_attr<std::int32_t>("restarts");
  o.de_tolerance = g.read_attr<double>("de_tolerance");
  o.polish_rounds = g.read_attr<std::int32_t>("polish_rounds");
  o.polish_iterations = g.read_attr<std::int32_t>("polish_iterations");
}

// The outline generator's parameters, if the file has them.
void read_generator(const h5::File& f, ShapeSet& set) {
  if (!f.exists("generator")) return;
  const Group g = f.open_group("generator");
  OutlineGenSpec s;
  s.count = g.read_attr<std::int32_t>("count");
  s.vertices = g.read_attr<std::int32_t>("vertices");
  s.max_harmonic = g.read_attr<std::int32_t>("max_harmonic");
  s.r0 = g.read_attr<double>("r0");
  s.d2 = g.read_attr<double>("d2");
  s.d3 = g.read_attr<double>("d3");
  s.d8 = g.read_attr<double>("d8");
  s.decay = g.read_attr<double>("decay");
  s.spread = g.read_attr<double>("spread");
  s.seed = g.read_attr<std::uint64_t>("seed");
  set.generator = s;
}

}  // namespace

// ---- writing -------------------------------------------------------------------------------------------

void write_shapes(const std::string& path, const ShapeSet& set) {
  check_storable(path, set);
  h5::AtomicFile af(path);
  h5::File& f = af.file();
  write_shapes_header(f, set);
  write_templates(f, set);
  write_grains(f, set);
  write_quality(f, set);
  write_fit(f, set);
  write_outlines(f, set);
  write_fit_options(f, set);
  write_generator(f, set);
  h5::seal_tree(f);
  af.commit();
}

// ---- reading -------------------------------------------------------------------------------------------

std::vector<TwoDiscTemplate> read_shape_templates(const std::string& path) {
  const h5::Seal seal = h5::check_seal(path, "/");  // every byte, before HDF5 reads any
  const h5::File f = h5::File::open_read(path);
  read_header(f, path, seal);
  return to_templates(read_template_columns(f));
}

ShapeSet read_shapes(const std::string& path) {
  const h5::Seal seal = h5::check_seal(path, "/");  // every byte, before HDF5 reads any
  const h5::File f = h5::File::open_read(path);
  ShapeSet set;
  set.provenance = read_header(f, path, seal);
  set.source = f.read_attr_string("source");
  set.source_digest = f.read_attr_string("source_digest");

  const TemplateColumns t = read_template_columns(f);
  const std::int64_t N = t.n;
  const auto n = static_cast<std::size_t>(N);
  const std::vector<TwoDiscTemplate> tmpl = to_templates(t);
  set.fits.resize(n);
  set.outlines.resize(n);
  for (std::size_t k = 0; k < n; ++k) set.fits[k].tmpl = tmpl[k];

  read_grains(f, set);
  read_quality(f, set);
  read_fit(f, set);
  read_outlines(f, set);
  read_fit_options(f, set);
  read_generator(f, set);
  return set;
}

std::vector<TwoDiscTemplate> deposit_templates(const std::string& path) {
  std::vector<TwoDiscTemplate> t;
  if (path.empty()) {
    const std::vector<ShapeFit> fits = fit_shapes(generate_outlines(OutlineGenSpec{}), FitOptions{});
    for (const ShapeFit& f : fits) t.push_back(f.tmpl);
    check_templates(t, "the built-in outline generator");
  } else {
    t = read_shape_templates(path);
    check_templates(t, path);
  }
  return t;
}

}  // namespace pilebed
