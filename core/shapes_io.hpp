#pragma once
// shapes.h5: the two-disc templates of the shape-fitting stage and their fit
// quality (results_schema/shapes.md). Written by pilebed-fit, read by
// pilebed-deposit. Same file conventions as the checkpoints: root attributes
// file_type = "pilebed shapes", schema_version, provenance; atomic write.
#include <string>
#include <vector>

#include "core/checkpoint.hpp"
#include "core/shape_fit.hpp"

namespace pilebed {

inline constexpr const char* kShapesFileType = "pilebed shapes";
inline constexpr int kShapesSchemaVersion = 1;

struct ShapeSet {
  std::vector<ShapeFit> fits;  // one per grain, in input order
  std::string source;          // "generator" or the outline file it came from
  std::string source_digest;   // digest of that outline file ("" for the generator)
  Provenance provenance;
};

void write_shapes(const std::string& path, const ShapeSet& set);
// InputError names the file and path: not HDF5, wrong file type, newer version, missing data.
ShapeSet read_shapes(const std::string& path);
// Just the templates (what deposition needs).
std::vector<TwoDiscTemplate> read_shape_templates(const std::string& path);

}  // namespace pilebed
