#pragma once
// shapes.h5: the two-disc templates of the shape-fitting stage and their fit
// quality (results_schema/shapes.md). Written by pilebed-fit, read by
// pilebed-deposit. Same file conventions as the checkpoints: root attributes
// file_type = "pilebed shapes", schema_version, provenance; atomic write.
// The layout, path by path, is results_schema/shapes.md; change the two
// together (tests/test_shapes_io.cpp fails when they differ).
#include <optional>
#include <string>
#include <vector>

#include "core/io/checkpoint.hpp"
#include "core/model/outline.hpp"
#include "core/model/deposit.hpp"
#include "core/model/shape_fit.hpp"

namespace pilebed {

inline constexpr const char* kShapesFileType = "pilebed shapes";
// Bump when a reader of the previous version would misread a new file (rule:
// results_schema/shapes.md, "Versioning"); readers refuse newer versions.
// Version 2: every object carries its content digest (h5::seal_tree).
inline constexpr int kShapesSchemaVersion = 2;

struct ShapeSet {
  std::vector<ShapeFit> fits;  // one per grain, in input order
  // The outline each fit was made from, same order; outlines[k].id must equal
  // fits[k].id (the file stores the id once). Kept so that a figure can draw
  // outline against fit, and so that a fit can be redone from the file alone.
  std::vector<Outline> outlines;
  std::string source;          // "generator" or the outline file it came from
  std::string source_digest;   // digest of that outline file ("" for the generator)
  // The options the fit ran with. options.seed must equal provenance.seed: the
  // file stores it once, as the root attribute `seed`.
  FitOptions options;
  // The generator's settings when source == "generator" (the outlines are
  // stored either way; this says how to draw them again).
  std::optional<OutlineGenSpec> generator;
  // Written: stage (default "fit"), program_version, git_revision and created
  // (filled in when empty), seed, threads. file_type and schema_version are
  // always this program's; scene_digest, parent_digest and partial do not
  // apply (source_digest is the lineage link) and are not stored.
  Provenance provenance;
};

// Atomic (h5::AtomicFile): a killed process leaves the old file or the new one.
// Error for a set that cannot be written as documented (no grains, outlines and
// fits of different counts or ids, seed mismatch, outline with < 3 vertices).
void write_shapes(const std::string& path, const ShapeSet& set);
// InputError names the file and path: not HDF5, wrong file type, newer version,
// missing data, wrong shape or type, non-finite or out-of-range values.
// Checks file_type and schema_version before anything else.
ShapeSet read_shapes(const std::string& path);
// Just the templates (what deposition needs), with the same header checks and
// the same checks of /templates; radii are > 0 and offsets finite.
std::vector<TwoDiscTemplate> read_shape_templates(const std::string& path);

// Templates for the bed: read_shape_templates(path), or with an empty path the built-in generator
// (generate_outlines with its defaults, 50 grains, fitted by fit_shapes with its defaults), each checked
// by check_templates (core/model/deposit.hpp).
std::vector<TwoDiscTemplate> deposit_templates(const std::string& shapes_path);

}  // namespace pilebed
