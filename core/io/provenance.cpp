// The root attributes of a checkpoint (checkpoint.hpp, Provenance): where a file comes from, written
// first and checked before anything else of the file is used.
#include <omp.h>

#include <ctime>

#include "core/base/error.hpp"
#include "core/io/checkpoint_parts.hpp"
#include "pilebed/version.hpp"

namespace pilebed {
namespace ckpt {

void write_root_attrs(const h5::Group& root, const Provenance& p) {
  root.write_attr("file_type", std::string(kCheckpointFileType));
  root.write_attr("schema_version", kCheckpointSchemaVersion);
  root.write_attr("program_version", p.program_version.empty() ? std::string(kProgramVersion) : p.program_version);
  root.write_attr("git_revision", p.git_revision.empty() ? std::string(kGitRevision) : p.git_revision);
  root.write_attr("stage", p.stage);
  root.write_attr("scene_digest", p.scene_digest);
  root.write_attr("parent_digest", p.parent_digest);
  root.write_attr("seed", p.seed);
  root.write_attr("threads", p.threads);
  root.write_attr("created", p.created.empty() ? iso8601_utc_now() : p.created);
  root.write_attr("partial", std::int32_t{p.partial ? 1 : 0});
}

Provenance check_header(const h5::File& f, const std::string& path, h5::Seal seal) {
  if (!f.has_attr("file_type"))
    throw InputError(path, "/@file_type", "\"" + std::string(kCheckpointFileType) + "\"",
                     "no such attribute (an HDF5 file, but not a pilebed checkpoint)");
  Provenance p;
  p.file_type = f.read_attr_string("file_type");
  if (p.file_type != kCheckpointFileType)
    throw InputError(path, "/@file_type", "\"" + std::string(kCheckpointFileType) + "\"", "\"" + p.file_type + "\"");
  p.schema_version = f.read_attr<std::int32_t>("schema_version");
  if (p.schema_version > kCheckpointSchemaVersion)
    throw InputError(path, "/@schema_version", "at most " + std::to_string(kCheckpointSchemaVersion),
                     std::to_string(p.schema_version) + " (written by a newer pilebed: use that version to read it)");
  if (p.schema_version < kCheckpointSchemaVersion)
    throw InputError(path, "/@schema_version", std::to_string(kCheckpointSchemaVersion),
                     std::to_string(p.schema_version) +
                         (p.schema_version == 1 ? " (written before restart digests: run the stage that wrote it again "
                                                  "with this pilebed)"
                          : p.schema_version == 2 ? " (written before the contacts kept their viscous forces, which the "
                                                    "ledger's books need: run the stage that wrote it again with this pilebed)"
                                                  : ""));
  if (seal != h5::Seal::intact)
    throw InputError(path, "file seal", "the seal pilebed writes in the first 4 KiB of every checkpoint",
                     "none: the file was not written by pilebed, or its first bytes were overwritten");
  // The root attributes (and the names of its members) are checked before any of them is used.
  h5::verify_object(f);
  p.stage = f.read_attr_string("stage");
  p.program_version = f.read_attr_string("program_version");
  p.git_revision = f.read_attr_string("git_revision");
  p.scene_digest = f.read_attr_string("scene_digest");
  p.parent_digest = f.read_attr_string("parent_digest");
  p.seed = f.read_attr<std::uint64_t>("seed");
  p.threads = f.read_attr<std::int32_t>("threads");
  p.created = f.read_attr_string("created");
  const std::int32_t partial = f.read_attr<std::int32_t>("partial");
  if (partial != 0 && partial != 1) throw InputError(path, "/@partial", "0 or 1", std::to_string(partial));
  p.partial = partial == 1;
  return p;
}

}  // namespace ckpt

std::string iso8601_utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return buf;
}

Provenance make_provenance(const std::string& stage, const std::string& scene_digest, const std::string& parent_digest,
                           std::uint64_t seed) {
  Provenance p;
  p.stage = stage;
  p.program_version = kProgramVersion;
  p.git_revision = kGitRevision;
  p.scene_digest = scene_digest;
  p.parent_digest = parent_digest;
  p.seed = seed;
  p.threads = omp_get_max_threads();
  return p;  // created stays empty: write_checkpoint stamps the time of writing
}

Provenance read_provenance(const std::string& path) {
  const h5::Seal seal = h5::check_seal(path, "/pilebed");
  const h5::File f = h5::File::open_read(path);
  return ckpt::check_header(f, path, seal);
}

}  // namespace pilebed
