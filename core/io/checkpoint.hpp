#pragma once
// Stage checkpoints (SPEC §5): one HDF5 file per stage output, and the rolling file of a run in
// progress. The layout, path by path with types, shapes and units, is results_schema/checkpoint.md;
// change the two together (tests/test_checkpoint.cpp fails when they differ).
//
// A file has three audiences, in three places:
//  - H5MD readers (/h5md, /particles, /observables, /parameters): a snapshot of the current frame
//    that generic tools understand;
//  - ParaView, through the XDMF sidecar (write_xdmf) that points into the H5MD groups and into the
//    contact and wall lines stored under /pilebed;
//  - pilebed itself: the module group /pilebed holds every member of World that a step reads, and
//    only /pilebed is read back. The other groups are views of the same state; a restart that
//    needed them would be a restart that breaks when a view changes.
//
// Restart contract: read_checkpoint(write_checkpoint(w)) gives a World whose next step_once
// produces exactly the bits the original's would. Bodies are stored in stable-id order, not slot
// order: the engine's results do not depend on slots (world.hpp), and stable-id order keeps the
// files of one run comparable frame to frame.
#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/base/digest.hpp"
#include "core/engine/world.hpp"
#include "core/model/stage_state.hpp"

namespace pilebed {

inline constexpr const char* kCheckpointFileType = "pilebed checkpoint";
// Bump when a reader of the previous version would misread a new file (see the schema page for
// the rule); readers refuse versions newer than their own.
// Version 2: content digests of the module and the root attributes (h5::seal_tree).
inline constexpr std::int32_t kCheckpointSchemaVersion = 3;

// Root attributes: where the file comes from.
struct Provenance {
  std::string file_type = kCheckpointFileType;
  std::string stage;                     // "deposit", "install", ...
  std::int32_t schema_version = kCheckpointSchemaVersion;
  std::string program_version;           // empty: filled from pilebed/version.hpp when written
  std::string git_revision;              // empty: likewise
  std::string scene_digest;              // digest of the scene definition the stage ran
  std::string parent_digest;             // digest_file() of the input checkpoint ("" for the first stage)
  std::uint64_t seed = 0;
  std::int32_t threads = 0;              // OpenMP threads of the writing process (results do not depend on it)
  std::string created;                   // ISO-8601 UTC; empty: the time of writing
  bool partial = false;                  // a rolling checkpoint of an unfinished run
};

// A Provenance for `stage` with program version, git revision and thread count filled in (`created`
// is left empty, so that each write stamps its own time).
Provenance make_provenance(const std::string& stage, const std::string& scene_digest = {},
                           const std::string& parent_digest = {}, std::uint64_t seed = 0);

struct Checkpoint {
  World world;  // ready to step: contact list, history and forces restored
  Provenance provenance;
  StageState state;
};

// Writes atomically (h5::AtomicFile): a killed process leaves the previous file or the new one.
// file_type and schema_version are always this program's; the output folder is checked first.
void write_checkpoint(const std::string& path, const World& world, const Provenance& provenance,
                      const StageState& state);

// Reads a checkpoint, checking in this order: an HDF5 file, file_type, schema_version, the digest
// of the root attributes, the stage (unless expected_stage is empty), every object of /pilebed
// against its content digest, not partial (unless
// allow_partial), then every dataset's presence, type and shape. Each failure is an InputError naming the file and the HDF5 path.
Checkpoint read_checkpoint(const std::string& path, const std::string& expected_stage, bool allow_partial = false);

// Only the root attributes (after the file_type, schema_version and root digest checks).
Provenance read_provenance(const std::string& path);

// The current time as ISO-8601 UTC, "2024-05-01T12:34:56Z".
std::string iso8601_utc_now();

// Writes "<name>.xdmf" beside "<name>.h5" (atomically): particles as a Polyvertex grid (radius,
// velocity, material, body id, species), touching contacts as a Polyline grid (force magnitude,
// normal force, kind), wall segments as a Polyline grid. Paths inside are relative, so the pair
// can be moved together. Returns the sidecar's path.
std::string write_xdmf(const std::string& h5path);
std::string xdmf_path_for(const std::string& h5path);

}  // namespace pilebed
