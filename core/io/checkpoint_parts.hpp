#pragma once
// The parts of a checkpoint file (checkpoint.hpp says what each audience reads), shared by the files
// that write and read them:
//   checkpoint.cpp       the restart module /pilebed: every member of World a step reads, written and
//                        read back bit for bit; write_checkpoint and read_checkpoint
//   checkpoint_h5md.cpp  the H5MD view: /h5md, /particles, /observables, /parameters
//   provenance.cpp       the root attributes: where a file comes from, checked before anything is read
//   xdmf.cpp             the XDMF sidecar for ParaView
// Not a public header: only core/io's checkpoint files include it.
#include <cstdint>
#include <string>
#include <vector>

#include "core/engine/world.hpp"
#include "core/io/checkpoint.hpp"
#include "core/io/h5.hpp"

namespace pilebed::ckpt {

inline std::int64_t n64(std::size_t n) { return static_cast<std::int64_t>(n); }

// Bodies in stable-id order; elements in the order of their bodies, each body's in local order.
struct Order {
  std::vector<std::int32_t> body_slots;  // by stable id
  std::vector<std::int32_t> elem_slots;  // file order
};
Order file_order(const World& w);

template <class T, class F> std::vector<T> gather_by(const std::vector<std::int32_t>& slots, F&& f) {
  std::vector<T> v(slots.size());
  for (std::size_t i = 0; i < slots.size(); ++i) v[i] = f(slots[i]);
  return v;
}

// ---- the restart module (checkpoint.cpp); the H5MD view writes the same two groups again
void write_params_attrs(const h5::Group& g, const SimParams& p);
void write_material_table(const h5::Group& g, const World& w);

// ---- the H5MD view (checkpoint_h5md.cpp)
void write_h5md_meta(const h5::Group& root);
void write_particles(const h5::Group& root, const World& w, const Order& o);
void write_observables(const h5::Group& root, const World& w);
void write_parameters(const h5::Group& root, const World& w);

// ---- provenance (provenance.cpp)
void write_root_attrs(const h5::Group& root, const Provenance& p);
// The root attributes of an open checkpoint, after the file_type, schema_version, seal and root digest
// checks (InputError naming `path` and the attribute).
Provenance check_header(const h5::File& f, const std::string& path, h5::Seal seal);

}  // namespace pilebed::ckpt
