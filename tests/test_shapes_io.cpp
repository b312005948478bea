// shapes.h5 (results_schema/shapes.md): a written set reads back bit for bit; the file holds exactly
// the documented paths with the documented types and shapes; damaged or foreign files are refused with
// an InputError naming the file and the path; and the pilebed-fit stage, where it is built, writes the
// same datasets on 1 and 2 threads and reaches the IoU target on the 49 `sand` grains.
#include <sys/wait.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <regex>
#include <sstream>

#include "core/io/checkpoint.hpp"
#include "core/base/error.hpp"
#include "core/io/h5.hpp"
#include "core/io/index.hpp"
#include "core/model/outline.hpp"
#include "core/model/shape_fit.hpp"
#include "core/io/shapes_io.hpp"

#ifndef PILEBED_SOURCE_DIR
#define PILEBED_SOURCE_DIR "."
#endif

using namespace pilebed;
namespace fs = std::filesystem;

namespace {

class ShapesTempDir {
 public:
  ShapesTempDir() {
    std::string tmpl = ::testing::TempDir() + "pilebed_shapes_XXXXXX";
    if (!::mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~ShapesTempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string operator/(const std::string& name) const { return (fs::path(path_) / name).string(); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

std::string slurp(const std::string& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

// A cheap fit: the file round trip does not care how good the fit is, only that every field is a
// real, non-trivial double.
FitOptions cheap_options(std::uint64_t seed) {
  FitOptions o;
  o.seed = seed;
  o.population = 8;
  o.max_generations = 10;
  o.restarts = 1;
  o.polish_rounds = 1;
  o.polish_iterations = 40;
  return o;
}

ShapeSet generated_set(int n, std::uint64_t seed = 7) {
  ShapeSet s;
  OutlineGenSpec g;
  g.count = n;
  g.vertices = 40;
  g.seed = 99;
  s.outlines = generate_outlines(g);
  s.options = cheap_options(seed);
  s.fits = fit_shapes(s.outlines, s.options);
  s.source = "generator";
  s.generator = g;
  s.provenance = make_provenance("fit", "", "", seed);
  s.provenance.created = "2024-05-01T12:34:56Z";
  return s;
}

// Outlines with ids a CSV or JSON file may carry, and no generator: the other branch of the format.
ShapeSet file_set() {
  ShapeSet s = generated_set(3, 11);
  s.generator.reset();
  const char* ids[] = {"a,b \"quoted\"", "grain\nwith newline", "\xc3\xa9t\xc3\xa9 \xe7\xa0\x82"};
  for (int k = 0; k < 3; ++k) s.outlines[k].id = s.fits[k].id = ids[k];
  s.source = "some/dir/outlines.json";
  s.source_digest = "xxh64:0123456789abcdef";
  // Values whose bits a careless conversion would lose.
  s.fits[0].quality.area_error = -0.0;
  s.fits[1].quality.polar_moment_error = std::numeric_limits<double>::denorm_min();
  s.fits[2].frame.angle = std::nextafter(3.0, 4.0);
  s.fits[2].evaluations = (std::int64_t{1} << 40) + 3;
  return s;
}

bool same_bits(double a, double b) { return std::bit_cast<std::uint64_t>(a) == std::bit_cast<std::uint64_t>(b); }

void expect_same_vec(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const std::string& what) {
  EXPECT_TRUE(same_bits(a.x(), b.x()) && same_bits(a.y(), b.y())) << what;
}

void expect_same_set(const ShapeSet& a, const ShapeSet& b, bool compare_run_attributes = true) {
  ASSERT_EQ(a.fits.size(), b.fits.size());
  ASSERT_EQ(a.outlines.size(), b.outlines.size());
  for (std::size_t k = 0; k < a.fits.size(); ++k) {
    const ShapeFit &x = a.fits[k], &y = b.fits[k];
    const std::string g = "grain " + std::to_string(k) + ": ";
    EXPECT_EQ(x.id, y.id) << g;
    for (int e = 0; e < 2; ++e) {
      expect_same_vec(x.tmpl.offset[e], y.tmpl.offset[e], g + "tmpl.offset");
      EXPECT_TRUE(same_bits(x.tmpl.radius[e], y.tmpl.radius[e])) << g << "tmpl.radius";
      expect_same_vec(x.discs[e].c, y.discs[e].c, g + "discs.c");
      EXPECT_TRUE(same_bits(x.discs[e].r, y.discs[e].r)) << g << "discs.r";
    }
    const FitQuality &p = x.quality, &q = y.quality;
    EXPECT_TRUE(same_bits(p.iou, q.iou) && same_bits(p.iou_one_disc, q.iou_one_disc) &&
                same_bits(p.area_error, q.area_error) && same_bits(p.centroid_offset, q.centroid_offset) &&
                same_bits(p.polar_moment_error, q.polar_moment_error) && same_bits(p.radius_ratio, q.radius_ratio) &&
                same_bits(p.spacing_ratio, q.spacing_ratio) && same_bits(p.element_sum_excess, q.element_sum_excess))
        << g << "quality";
    expect_same_vec(x.frame.centroid, y.frame.centroid, g + "frame.centroid");
    EXPECT_TRUE(same_bits(x.frame.angle, y.frame.angle) && same_bits(x.frame.scale, y.frame.scale)) << g << "frame";
    expect_same_vec(x.one_disc.c, y.one_disc.c, g + "one_disc.c");
    EXPECT_TRUE(same_bits(x.one_disc.r, y.one_disc.r)) << g << "one_disc.r";
    EXPECT_EQ(x.evaluations, y.evaluations) << g;
    EXPECT_EQ(a.outlines[k].id, b.outlines[k].id) << g;
    ASSERT_EQ(a.outlines[k].pts.size(), b.outlines[k].pts.size()) << g;
    for (std::size_t i = 0; i < a.outlines[k].pts.size(); ++i)
      expect_same_vec(a.outlines[k].pts[i], b.outlines[k].pts[i], g + "outline vertex " + std::to_string(i));
  }
  EXPECT_EQ(a.source, b.source);
  EXPECT_EQ(a.source_digest, b.source_digest);
  const FitOptions &o = a.options, &p = b.options;
  EXPECT_EQ(o.seed, p.seed);
  EXPECT_EQ(o.population, p.population);
  EXPECT_EQ(o.max_generations, p.max_generations);
  EXPECT_EQ(o.restarts, p.restarts);
  EXPECT_TRUE(same_bits(o.de_tolerance, p.de_tolerance));
  EXPECT_EQ(o.polish_rounds, p.polish_rounds);
  EXPECT_EQ(o.polish_iterations, p.polish_iterations);
  ASSERT_EQ(a.generator.has_value(), b.generator.has_value());
  if (a.generator) {
    const OutlineGenSpec &g = *a.generator, &h = *b.generator;
    EXPECT_EQ(g.count, h.count);
    EXPECT_EQ(g.vertices, h.vertices);
    EXPECT_EQ(g.max_harmonic, h.max_harmonic);
    EXPECT_TRUE(same_bits(g.r0, h.r0) && same_bits(g.d2, h.d2) && same_bits(g.d3, h.d3) && same_bits(g.d8, h.d8) &&
                same_bits(g.decay, h.decay) && same_bits(g.spread, h.spread));
    EXPECT_EQ(g.seed, h.seed);
  }
  const Provenance &r = a.provenance, &s = b.provenance;
  EXPECT_EQ(r.stage, s.stage);
  EXPECT_EQ(r.program_version, s.program_version);
  EXPECT_EQ(r.git_revision, s.git_revision);
  EXPECT_EQ(r.seed, s.seed);
  if (compare_run_attributes) {
    EXPECT_EQ(r.created, s.created);
    EXPECT_EQ(r.threads, s.threads);
  }
}

}  // namespace

// ===========================================================================================================
// Round trip
// ===========================================================================================================

TEST(ShapesIo, RoundTripIsBitExact) {
  ShapesTempDir dir;
  ShapeSet no_ids = generated_set(2);  // an empty id column: a zero-length dataset
  for (int k = 0; k < 2; ++k) no_ids.outlines[k].id = no_ids.fits[k].id = "";
  for (const ShapeSet& s : {generated_set(6), file_set(), no_ids}) {
    const std::string p = dir / "shapes.h5";
    write_shapes(p, s);
    const ShapeSet r = read_shapes(p);
    EXPECT_EQ(r.provenance.file_type, kShapesFileType);
    EXPECT_EQ(r.provenance.schema_version, kShapesSchemaVersion);
    expect_same_set(s, r);
    const std::vector<TwoDiscTemplate> t = read_shape_templates(p);
    ASSERT_EQ(t.size(), s.fits.size());
    for (std::size_t k = 0; k < t.size(); ++k)
      for (int e = 0; e < 2; ++e) {
        expect_same_vec(t[k].offset[e], s.fits[k].tmpl.offset[e], "templates");
        EXPECT_TRUE(same_bits(t[k].radius[e], s.fits[k].tmpl.radius[e]));
      }
    // Written again from what was read: the same bytes (no modification times, nothing lost).
    write_shapes(dir / "again.h5", r);
    EXPECT_EQ(digest_file(p), digest_file(dir / "again.h5"));
  }
  // Nothing but the final files is left behind (the temporary files were renamed into place).
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, 2);
}

TEST(ShapesIo, WriterRefusesInconsistentSets) {
  ShapesTempDir dir;
  const std::string p = dir / "bad.h5";
  auto refused = [&](ShapeSet s, const char* fragment) {
    try {
      write_shapes(p, s);
      ADD_FAILURE() << "written without error; expected '" << fragment << "'";
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find(fragment), std::string::npos) << e.what();
    }
    EXPECT_FALSE(fs::exists(p));
  };
  const ShapeSet good = generated_set(2);
  ShapeSet s = good;
  s.fits.clear(), s.outlines.clear();
  refused(s, "at least one grain");
  s = good;
  s.outlines.pop_back();
  refused(s, "outlines");
  s = good;
  s.outlines[1].id = "other";
  refused(s, "'other'");
  s = good;
  s.provenance.seed += 1;
  refused(s, "seed");
  try {
    write_shapes(dir / "no/such/folder/shapes.h5", good);
    ADD_FAILURE() << "written into a missing folder";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("no/such/folder"), std::string::npos) << e.what();
  }
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir.path())) files += e.is_regular_file();
  EXPECT_EQ(files, 0) << "a refused write left a file";
}

// ===========================================================================================================
// The schema page and the file agree
// ===========================================================================================================

namespace {

struct DocRow {
  std::string path, kind, type, shape;
};

// Rows of the page's tables whose first cell is a path in backticks starting with '/':
// | path | kind | type | shape | unit | meaning |.
std::vector<DocRow> documented_rows(const std::string& md) {
  std::vector<DocRow> out;
  std::istringstream in(md);
  std::string line;
  const std::regex row(R"(^\|\s*`(/[^`]*)`\s*\|([^|]*)\|([^|]*)\|([^|]*)\|)");
  auto trim = [](std::string s) {
    const auto a = s.find_first_not_of(" \t"), b = s.find_last_not_of(" \t");
    return a == std::string::npos ? std::string() : s.substr(a, b - a + 1);
  };
  while (std::getline(in, line)) {
    std::smatch m;
    if (std::regex_search(line, m, row)) out.push_back({m[1].str(), trim(m[2]), trim(m[3]), trim(m[4])});
  }
  return out;
}

// "[N][2][2]" -> the lengths for a file of n grains, m vertices, k id bytes.
h5::Shape documented_shape(const std::string& s, std::int64_t n, std::int64_t m, std::int64_t k) {
  h5::Shape out;
  const std::regex dim(R"(\[([^\]]*)\])");
  for (auto it = std::sregex_iterator(s.begin(), s.end(), dim); it != std::sregex_iterator(); ++it) {
    const std::string d = (*it)[1].str();
    if (d.empty()) continue;  // "[]": a scalar
    if (d == "N") out.push_back(n);
    else if (d == "N+1") out.push_back(n + 1);
    else if (d == "M") out.push_back(m);
    else if (d == "K") out.push_back(k);
    else out.push_back(std::stoll(d));
  }
  return out;
}

// Reads the object at `path` as the documented type; an InputError if it is not that type or shape.
void read_as_documented(const h5::File& f, const DocRow& r, const h5::Shape& shape) {
  const std::size_t at = r.path.find('@');
  if (at != std::string::npos) {
    const std::string gp = r.path.substr(0, at), name = r.path.substr(at + 1);
    const h5::Object o = gp == "/" ? static_cast<const h5::Object&>(f) : f.open(gp.substr(1));
    if (r.type == "string") o.read_attr_string(name);
    else if (r.type == "int32") o.read_attr<std::int32_t>(name);
    else if (r.type == "uint64") o.read_attr<std::uint64_t>(name);
    else if (r.type == "float64") o.read_attr<double>(name);
    else FAIL() << r.path << ": undocumented attribute type '" << r.type << "'";
    return;
  }
  const std::size_t slash = r.path.rfind('/');
  const std::string gp = r.path.substr(0, slash), name = r.path.substr(slash + 1);
  const h5::Group g = gp.empty() ? static_cast<const h5::Group&>(f) : f.open_group(gp.substr(1));
  if (r.type == "float64") g.read<double>(name, shape);
  else if (r.type == "int64") g.read<std::int64_t>(name, shape);
  else if (r.type == "uint8") g.read<std::uint8_t>(name, shape);
  else FAIL() << r.path << ": undocumented dataset type '" << r.type << "'";
}

}  // namespace

TEST(ShapesIo, FileMatchesTheSchemaPage) {
  const std::string page = std::string(PILEBED_SOURCE_DIR) + "/results_schema/shapes.md";
  const std::string md = slurp(page);
  ASSERT_FALSE(md.empty()) << "cannot read " << page;
  const std::vector<DocRow> doc = documented_rows(md);
  ASSERT_GT(doc.size(), 40u);

  ShapesTempDir dir;
  const ShapeSet s = generated_set(5);  // generated: /generator is present, so every row applies
  write_shapes(dir / "s.h5", s);
  const h5::File f = h5::File::open_read(dir / "s.h5");
  const std::vector<std::string> have = f.list_contents();

  std::int64_t m = 0, k = 0;
  for (const Outline& o : s.outlines) m += static_cast<std::int64_t>(o.pts.size());
  for (const ShapeFit& x : s.fits) k += static_cast<std::int64_t>(x.id.size());
  const auto n = static_cast<std::int64_t>(s.fits.size());

  // Content digests: the rows with <member> describe one on every object; check exactly that.
  const std::string dg = std::string("@") + h5::kDigestAttr;
  auto is_digest = [&](const std::string& p) { return p.size() > dg.size() && p.compare(p.size() - dg.size(), dg.size(), dg) == 0; };
  int digests = 0;
  for (const std::string& p : have) {
    if (is_digest(p)) { ++digests; continue; }
    if (p.find('@') != std::string::npos) continue;
    EXPECT_TRUE(std::find(have.begin(), have.end(), p + dg) != have.end()) << p << " has no content digest";
  }
  EXPECT_TRUE(std::find(have.begin(), have.end(), "/" + dg) != have.end()) << "the root has no content digest";
  EXPECT_GE(digests, 30);
  for (const std::string& p : have) {
    if (is_digest(p)) continue;
    bool ok = false;
    for (const DocRow& r : doc) ok = ok || r.path == p;
    EXPECT_TRUE(ok) << p << " is in the file but not in results_schema/shapes.md";
  }
  for (const DocRow& r : doc) {
    if (r.path.find('<') != std::string::npos) continue;  // the digest rows, checked above
    bool ok = false;
    for (const std::string& p : have) ok = ok || r.path == p;
    EXPECT_TRUE(ok) << r.path << " is documented but not in the file";
    if (!ok) continue;
    if (r.kind == "group") {
      EXPECT_NO_THROW(f.open_group(r.path.substr(1))) << r.path << " is documented as a group";
      continue;
    }
    EXPECT_TRUE(r.kind == "attribute" || r.kind == "dataset") << r.path << ": kind '" << r.kind << "'";
    EXPECT_EQ(r.kind == "attribute", r.path.find('@') != std::string::npos) << r.path;
    const h5::Shape shape = documented_shape(r.shape, n, m, k);
    try {
      read_as_documented(f, r, shape);
    } catch (const InputError& e) {
      ADD_FAILURE() << r.path << " is not " << r.type << " " << r.shape << " as documented: " << e.what();
    }
  }
  const std::string ver = "schema version " + std::to_string(kShapesSchemaVersion);
  EXPECT_NE(md.find(ver), std::string::npos) << "the page's title must name " << ver;
}

// ===========================================================================================================
// Bad input: an InputError naming the file and the path
// ===========================================================================================================

namespace {

class BadShapes : public ::testing::Test {
 protected:
  void SetUp() override {
    set_ = generated_set(3);
    good_ = dir_ / "good.h5";
    write_shapes(good_, set_);
  }
  // A fresh copy of the good file to damage.
  std::string copy(const std::string& name) {
    const std::string p = dir_ / name;
    fs::copy_file(good_, p, fs::copy_options::overwrite_existing);
    return p;
  }
  ShapesTempDir dir_;
  ShapeSet set_;
  std::string good_;
};

template <class Read>
void expect_refused_by(Read read, const std::string& path, const std::vector<std::string>& fragments) {
  try {
    read(path);
    ADD_FAILURE() << path << ": read without error";
  } catch (const InputError& e) {
    const std::string m = e.what();
    EXPECT_EQ(e.file(), path) << m;
    EXPECT_NE(m.find(path), std::string::npos) << m;
    for (const std::string& f : fragments) EXPECT_NE(m.find(f), std::string::npos) << "'" << f << "' not in: " << m;
  } catch (const std::exception& e) {
    ADD_FAILURE() << path << ": not an InputError: " << e.what();
  }
}

void expect_refused(const std::string& path, const std::vector<std::string>& fragments, bool templates_too = true) {
  expect_refused_by([](const std::string& p) { read_shapes(p); }, path, fragments);
  if (templates_too) expect_refused_by([](const std::string& p) { read_shape_templates(p); }, path, fragments);
}

}  // namespace

TEST_F(BadShapes, MissingFile) { expect_refused(dir_ / "nothing.h5", {}); }

TEST_F(BadShapes, NotHdf5) {
  const std::string p = dir_ / "outlines.h5";
  std::ofstream(p) << "grain,x,y\ng,0,0\n";
  expect_refused(p, {"HDF5"});
}

TEST_F(BadShapes, Truncated) {
  const std::string p = dir_ / "truncated.h5";
  const std::string bytes = slurp(good_);
  std::ofstream(p, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size() / 2));
  expect_refused(p, {});
}

TEST_F(BadShapes, OtherFileType) {
  const std::string p = dir_ / "checkpoint.h5";
  {
    h5::File f = h5::File::create(p);
    f.write_attr("file_type", std::string(kCheckpointFileType));
    f.write_attr("schema_version", std::int32_t{1});
  }
  expect_refused(p, {"/@file_type", "pilebed shapes", "pilebed checkpoint"});
  const std::string q = dir_ / "plain.h5";
  h5::File::create(q).close();
  expect_refused(q, {"/@file_type", "pilebed shapes"});
}

TEST_F(BadShapes, NewerVersion) {
  const std::string p = copy("newer.h5");
  h5::File::open_rw(p).write_attr("schema_version", std::int32_t{kShapesSchemaVersion + 1});
  h5::reseal_file(p);
  expect_refused(p, {"/@schema_version", std::to_string(kShapesSchemaVersion + 1), "newer"});
  h5::File::open_rw(p).write_attr("schema_version", std::int32_t{0});
  h5::reseal_file(p);
  expect_refused(p, {"/@schema_version"});
}

// Every dataset and group the reader needs, removed in turn, is named in the refusal.
TEST_F(BadShapes, EveryMissingPathIsNamed) {
  int checked = 0;
  for (const std::string& path : h5::File::open_read(good_).list_contents()) {
    if (path.find('@') != std::string::npos) continue;
    const std::string p = copy("missing.h5");
    {
      const h5::File f = h5::File::open_rw(p);
      f.remove(path.substr(1));
      h5::seal_tree(f);  // intact, but without the path: the reader must name it
    }
    h5::reseal_file(p);
    if (path == "/generator") {  // optional: the file reads, without generator settings
      EXPECT_FALSE(read_shapes(p).generator.has_value());
      continue;
    }
    const bool templates = path.rfind("/templates", 0) == 0;
    expect_refused(p, {path}, templates);
    if (!templates) {
      EXPECT_NO_THROW(read_shape_templates(p)) << "deposition needs only /templates; " << path;
    }
    ++checked;
  }
  EXPECT_GE(checked, 27);
}

// Every attribute, replaced by one of the wrong type, is named in the refusal.
TEST_F(BadShapes, EveryAttributeOfTheWrongTypeIsNamed) {
  int checked = 0;
  for (const std::string& path : h5::File::open_read(good_).list_contents()) {
    const std::size_t at = path.find('@');
    if (at == std::string::npos || path.substr(at + 1) == h5::kDigestAttr) continue;
    const std::string p = copy("attr.h5");
    {
      h5::File f = h5::File::open_rw(p);
      const std::string gp = path.substr(0, at), name = path.substr(at + 1);
      const h5::Object o = gp == "/" ? static_cast<const h5::Object&>(f) : f.open(gp.substr(1));
      // A string where a number is expected and a number where a string is: both are type errors.
      bool is_string = true;
      try {
        o.read_attr_string(name);
      } catch (const InputError&) {
        is_string = false;
      }
      if (is_string) o.write_attr(name, 1.5);
      else o.write_attr(name, std::string("1.5"));
      h5::seal_tree(f);
    }
    h5::reseal_file(p);
    expect_refused_by([](const std::string& q) { read_shapes(q); }, p, {path});
    ++checked;
  }
  EXPECT_GE(checked, 26);
}

namespace {

// Replaces one dataset of a copy of the good file and gives the file fresh content digests: an intact
// file with wrong content, which the reader's own checks must refuse (damage is the digests' part).
template <class T>
std::string replaced(const std::string& p, const std::string& group, const std::string& ds, const std::vector<T>& v,
                     const h5::Shape& shape) {
  {
    const h5::File f = h5::File::open_rw(p);
    f.remove(group + "/" + ds);
    f.open_group(group).write(ds, v, shape);
    h5::seal_tree(f);
  }
  h5::reseal_file(p);
  return p;
}

}  // namespace

TEST_F(BadShapes, WrongShapeOrType) {
  const std::int64_t n = static_cast<std::int64_t>(set_.fits.size());
  expect_refused(replaced(copy("shape.h5"), "templates", "radius", std::vector<double>(3 * n, 0.1), {n, 3}),
                 {"/templates/radius", "[2]", "[3]"});
  expect_refused(replaced(copy("rows.h5"), "templates", "offset", std::vector<double>(4 * (n - 1), 0.1), {n - 1, 2, 2}),
                 {"/templates/offset", "[" + std::to_string(n) + "][2][2]"});
  expect_refused(replaced(copy("quality.h5"), "quality", "iou", std::vector<double>(n + 1, 0.9), {n + 1}),
                 {"/quality/iou", "[" + std::to_string(n) + "]"}, false);
  expect_refused(replaced(copy("type.h5"), "fit", "evaluations", std::vector<double>(n, 1.0), {n}),
                 {"/fit/evaluations", "int64"}, false);
}

TEST_F(BadShapes, BadValues) {
  const std::int64_t n = static_cast<std::int64_t>(set_.fits.size());
  auto replace = [&](const std::string& name, const std::string& group, const std::string& ds, const auto& values,
                     const h5::Shape& shape) { return replaced(copy(name), group, ds, values, shape); };
  std::vector<double> r(2 * n, 0.25);
  r[3] = -0.1;
  expect_refused(replace("neg.h5", "templates", "radius", r, {n, 2}), {"/templates/radius[1][1]", "> 0"});
  r[3] = std::nan("");
  expect_refused(replace("nan.h5", "templates", "radius", r, {n, 2}), {"/templates/radius[1][1]"});
  std::vector<double> off(4 * n, 0.1);
  off[6] = std::numeric_limits<double>::infinity();
  expect_refused(replace("inf.h5", "templates", "offset", off, {n, 2, 2}), {"/templates/offset[1][1][0]", "finite"});

  // CSR offsets that do not add up to the data they index.
  std::vector<std::int64_t> o = h5::File::open_read(good_).open_group("outlines").read<std::int64_t>("offset", {n + 1});
  std::vector<std::int64_t> bad = o;
  bad[n] += 1;
  expect_refused(replace("end.h5", "outlines", "offset", bad, {n + 1}), {"/outlines/offset[" + std::to_string(n) + "]"},
                 false);
  bad = o;
  bad[1] = 2;  // a grain of 2 vertices
  expect_refused(replace("short.h5", "outlines", "offset", bad, {n + 1}), {"/outlines/offset[1]", "at least"}, false);
  bad = o;
  bad[0] = 1;
  expect_refused(replace("start.h5", "outlines", "offset", bad, {n + 1}), {"/outlines/offset[0]"}, false);
  std::vector<std::int64_t> ids =
      h5::File::open_read(good_).open_group("grains").read<std::int64_t>("id_offset", {n + 1});
  std::swap(ids[1], ids[2]);
  expect_refused(replace("ids.h5", "grains", "id_offset", ids, {n + 1}), {"/grains/id_offset[2]"}, false);
}

// ===========================================================================================================
// The stage: pilebed-fit (skipped where the binary is not built)
// ===========================================================================================================

namespace {

std::string fit_binary() {
#ifdef PILEBED_BINARY_DIR
  const std::string p = std::string(PILEBED_BINARY_DIR) + "/pilebed-fit";
  return fs::exists(p) ? p : std::string();
#else
  return {};
#endif
}

// Runs a command line through the shell; its exit status (-1 if it did not exit).
int run_cmd(const std::string& cmd) {
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

std::string q(const std::string& s) { return "'" + s + "'"; }

}  // namespace

TEST(FitStage, SameDatasetsOnOneAndTwoThreads) {
  const std::string bin = fit_binary();
  if (bin.empty()) GTEST_SKIP() << "pilebed-fit is not built";
  ShapesTempDir dir;
  const std::string a = dir / "t1.h5", b = dir / "t2.h5", idx = dir / "index.sqlite";
  ASSERT_EQ(run_cmd(q(bin) + " --generate 10 --threads 1 --seed 5 --index " + q(idx) + " --out " + q(a) + " >" +
                    q(dir / "t1.txt") + " 2>&1"),
            0)
      << slurp(dir / "t1.txt");
  ASSERT_EQ(run_cmd(q(bin) + " --generate 10 --threads 2 --seed 5 --out " + q(b) + " >" + q(dir / "t2.txt") + " 2>&1"),
            0)
      << slurp(dir / "t2.txt");
  const ShapeSet x = read_shapes(a), y = read_shapes(b);
  EXPECT_EQ(x.provenance.threads, 1);
  EXPECT_EQ(y.provenance.threads, 2);
  expect_same_set(x, y, /*compare_run_attributes=*/false);
  EXPECT_EQ(h5::File::open_read(a).list_contents(), h5::File::open_read(b).list_contents());
  ASSERT_EQ(x.fits.size(), 10u);
  EXPECT_EQ(x.source, "generator");
  EXPECT_EQ(x.provenance.seed, 5u);

  // The stage's parallel loop keys grains as fit_shapes does: the same fits as the library call.
  OutlineGenSpec g;
  g.count = 10;
  FitOptions o;
  o.seed = 5;
  ShapeSet lib = x;
  lib.outlines = generate_outlines(g);
  lib.fits = fit_shapes(lib.outlines, o);
  expect_same_set(lib, x);

  const std::string out = slurp(dir / "t1.txt");
  EXPECT_NE(out.find("mean two-disc IoU"), std::string::npos) << out;
  EXPECT_NE(out.find("gen9"), std::string::npos) << out;

  // The run is in the index, with the output's digest.
  const Index index(idx, Index::Mode::read_only);
  const Table t = index.query("SELECT stage, status, output_digest FROM runs");
  ASSERT_EQ(t.rows.size(), 1u);
  EXPECT_EQ(*t.rows[0][0].text, "fit");
  EXPECT_EQ(*t.rows[0][1].text, "ok");
  EXPECT_EQ(*t.rows[0][2].text, digest_file(a));
}

TEST(FitStage, BadInputExitsWithTwoAndWritesNothing) {
  const std::string bin = fit_binary();
  if (bin.empty()) GTEST_SKIP() << "pilebed-fit is not built";
  ShapesTempDir dir;
  const std::string csv = dir / "bad.csv", out = dir / "shapes.h5", idx = dir / "index.sqlite";
  std::ofstream(csv) << "grain,x,y\ng,0,0\ng,1,0\ng,1,oops\n";
  EXPECT_EQ(run_cmd(q(bin) + " --outlines " + q(csv) + " --index " + q(idx) + " --out " + q(out) + " >" +
                    q(dir / "err.txt") + " 2>&1"),
            2);
  const std::string err = slurp(dir / "err.txt");
  EXPECT_NE(err.find("pilebed-fit: "), std::string::npos) << err;
  EXPECT_NE(err.find(csv), std::string::npos) << err;
  EXPECT_FALSE(fs::exists(out));
  EXPECT_FALSE(fs::exists(idx)) << "bad input must leave the index untouched";

  EXPECT_EQ(run_cmd(q(bin) + " --generate 2 --out " + q(dir / "missing/shapes.h5") + " >/dev/null 2>&1"), 2);
  EXPECT_EQ(run_cmd(q(bin) + " --generate 0 --out " + q(out) + " >/dev/null 2>&1"), 2);
  EXPECT_EQ(run_cmd(q(bin) + " --outlines " + q(csv) + " --generate 3 --out " + q(out) + " >/dev/null 2>&1"), 2);
  EXPECT_EQ(run_cmd(q(bin) + " --help >/dev/null 2>&1"), 0);
  EXPECT_EQ(run_cmd(q(bin) + " --version >/dev/null 2>&1"), 0);
  EXPECT_FALSE(fs::exists(out));
}

// The target on real sand (skipped where the data set or python3-rdata is absent: the converter exits 77).
TEST(FitStage, SandDataSet) {
  const std::string bin = fit_binary();
  if (bin.empty()) GTEST_SKIP() << "pilebed-fit is not built";
  ShapesTempDir dir;
  const std::string csv = dir / "sand.csv", out = dir / "shapes_sand.h5";
  std::string py = "python3";
  if (const char* p = std::getenv("PILEBED_PYTHON")) py = p;
  else if (fs::exists("/usr/bin/python3")) py = "/usr/bin/python3";  // where python3-rdata is installed
  const int status = run_cmd(q(py) + " " + q(std::string(PILEBED_SOURCE_DIR) + "/workflows/tools/sand_outlines.py") +
                             " -o " + q(csv) + " 2>/dev/null");
  if (status == 77 || status == 127) GTEST_SKIP() << "sand data set or python3-rdata not available";
  ASSERT_EQ(status, 0);
  ASSERT_EQ(run_cmd(q(bin) + " --outlines " + q(csv) + " --threads 2 --out " + q(out) + " >" + q(dir / "fit.txt") +
                    " 2>&1"),
            0)
      << slurp(dir / "fit.txt");
  const ShapeSet s = read_shapes(out);
  ASSERT_EQ(s.fits.size(), 49u);
  EXPECT_EQ(s.source, csv);
  EXPECT_EQ(s.source_digest, digest_file(csv));
  EXPECT_FALSE(s.generator.has_value());
  double iou2 = 0, iou1 = 0;
  for (const ShapeFit& f : s.fits) iou2 += f.quality.iou / 49, iou1 += f.quality.iou_one_disc / 49;
  std::printf("[ sand ] pilebed-fit: mean IoU two-disc %.4f, one-disc %.4f\n", iou2, iou1);
  RecordProperty("mean_iou_two_disc", std::to_string(iou2));
  EXPECT_GE(iou2, 0.90);
  // The outlines in the file are the CSV's, vertex for vertex.
  const std::vector<Outline> in = read_outlines(csv);
  ASSERT_EQ(in.size(), s.outlines.size());
  for (std::size_t k = 0; k < in.size(); ++k) {
    EXPECT_EQ(in[k].id, s.outlines[k].id);
    EXPECT_EQ(in[k].pts, s.outlines[k].pts);
  }
}
