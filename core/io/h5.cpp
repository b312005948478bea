#include "core/io/h5.hpp"

#include <fcntl.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <hdf5.h>

#include <algorithm>
#include <csignal>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <functional>

#include "core/base/digest.hpp"
#include "core/base/error.hpp"

// Exported by every HDF5 since 1.8.7 (its metadata checksum, Jenkins' lookup3), though declared only
// in its private headers; File::image needs it to repair the superblock checksum of a file image.
extern "C" std::uint32_t H5_checksum_metadata(const void* data, std::size_t len, std::uint32_t initval);

namespace pilebed::h5 {

static_assert(sizeof(hid_t) == sizeof(std::int64_t) && std::is_signed_v<hid_t>,
              "Handle stores an hid_t in a std::int64_t");

namespace {

// HDF5 prints its own error stack to stderr by default: a wall of text that names library
// internals. We turn it off and report the innermost cause inside our own message instead.
void silence() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }

herr_t walk_cb(unsigned n, const H5E_error2_t* e, void* data) {
  auto* out = static_cast<std::string*>(data);
  if (n == 0 && e && e->desc) *out = e->desc;
  return 0;
}

// The most specific message on HDF5's error stack (the stack is cleared).
std::string h5_cause() {
  std::string out;
  H5Ewalk2(H5E_DEFAULT, H5E_WALK_UPWARD, walk_cb, &out);
  H5Eclear2(H5E_DEFAULT);
  return out.empty() ? std::string("HDF5 reported no cause") : out;
}

[[noreturn]] void write_fail(const std::string& file, const std::string& path, const std::string& what) {
  throw Error(file + ": " + path + ": cannot " + what + " (" + h5_cause() + ")");
}

// Closes a temporary id at scope exit.
struct Tmp {
  hid_t id;
  explicit Tmp(hid_t i) : id(i) {}
  ~Tmp() {
    if (id >= 0) H5Idec_ref(id);
  }
  Tmp(const Tmp&) = delete;
  Tmp& operator=(const Tmp&) = delete;
  operator hid_t() const { return id; }
};

template <class T> hid_t mem_type();
template <> hid_t mem_type<double>() { return H5T_NATIVE_DOUBLE; }
template <> hid_t mem_type<std::int32_t>() { return H5T_NATIVE_INT32; }
template <> hid_t mem_type<std::int64_t>() { return H5T_NATIVE_INT64; }
template <> hid_t mem_type<std::uint64_t>() { return H5T_NATIVE_UINT64; }
template <> hid_t mem_type<std::uint8_t>() { return H5T_NATIVE_UINT8; }

template <class T> hid_t file_type();
template <> hid_t file_type<double>() { return H5T_IEEE_F64LE; }
template <> hid_t file_type<std::int32_t>() { return H5T_STD_I32LE; }
template <> hid_t file_type<std::int64_t>() { return H5T_STD_I64LE; }
template <> hid_t file_type<std::uint64_t>() { return H5T_STD_U64LE; }
template <> hid_t file_type<std::uint8_t>() { return H5T_STD_U8LE; }

template <class T> std::string type_name() {
  if constexpr (std::is_same_v<T, double>) return "float64";
  else if constexpr (std::is_signed_v<T>) return "int" + std::to_string(8 * sizeof(T));
  else return "uint" + std::to_string(8 * sizeof(T));
}

std::string describe_type(hid_t t) {
  const H5T_class_t c = H5Tget_class(t);
  const std::size_t sz = H5Tget_size(t);
  switch (c) {
    case H5T_FLOAT: return "float" + std::to_string(8 * sz);
    case H5T_INTEGER: return (H5Tget_sign(t) == H5T_SGN_NONE ? "uint" : "int") + std::to_string(8 * sz);
    case H5T_STRING: return "string";
    case H5T_COMPOUND: return "compound";
    case H5T_ENUM: return "enum";
    default: return "HDF5 type class " + std::to_string(static_cast<int>(c));
  }
}

template <class T> bool type_matches(hid_t t) {
  const H5T_class_t c = H5Tget_class(t);
  if (H5Tget_size(t) != sizeof(T)) return false;
  if constexpr (std::is_same_v<T, double>) return c == H5T_FLOAT;
  else return c == H5T_INTEGER && (H5Tget_sign(t) == H5T_SGN_NONE) == std::is_unsigned_v<T>;
}

Shape space_shape(hid_t space) {
  const int rank = H5Sget_simple_extent_ndims(space);
  if (rank < 0) return {};
  std::vector<hsize_t> d(static_cast<std::size_t>(rank));
  if (rank > 0) H5Sget_simple_extent_dims(space, d.data(), nullptr);
  Shape s;
  for (hsize_t v : d) s.push_back(static_cast<std::int64_t>(v));
  return s;
}

std::int64_t count_of(const Shape& s) {
  std::int64_t n = 1;
  for (std::int64_t v : s) n *= v;
  return n;
}

hid_t make_space(const Shape& shape) {
  if (shape.empty()) return H5Screate(H5S_SCALAR);
  std::vector<hsize_t> d;
  for (std::int64_t v : shape) d.push_back(static_cast<hsize_t>(v));
  return H5Screate_simple(static_cast<int>(d.size()), d.data(), nullptr);
}

// A fixed-length UTF-8 string type holding n bytes plus the terminator.
hid_t fixed_string_type(std::size_t n) {
  hid_t t = H5Tcopy(H5T_C_S1);
  H5Tset_size(t, std::max<std::size_t>(1, n + 1));
  H5Tset_strpad(t, H5T_STR_NULLTERM);
  H5Tset_cset(t, H5T_CSET_UTF8);
  return t;
}

bool deflate_available() {
  static const bool ok = H5Zfilter_avail(H5Z_FILTER_DEFLATE) > 0 && H5Zfilter_avail(H5Z_FILTER_SHUFFLE) > 0;
  return ok;
}

std::string join_path(const std::string& base, const std::string& name) {
  if (!name.empty() && name[0] == '/') return name;
  return base == "/" ? "/" + name : base + "/" + name;
}

std::string parent_dir(const std::string& path) {
  const std::filesystem::path p(path);
  const std::string d = p.parent_path().string();
  return d.empty() ? std::string(".") : d;
}

void fsync_path(const std::string& path, bool directory) {
  const int fd = ::open(path.c_str(), directory ? (O_RDONLY | O_DIRECTORY) : O_RDONLY);
  if (fd < 0) throw Error(path + ": cannot open for fsync: " + std::strerror(errno));
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  // Some file systems refuse fsync on a folder (EINVAL); the rename is then as durable as it gets.
  if (rc != 0 && !(directory && (err == EINVAL || err == EBADF)))
    throw Error(path + ": fsync failed: " + std::strerror(err));
}

// Removes ".<name>.tmp.<pid>" files of processes that no longer run: what a killed writer left.
void remove_stale_temps(const std::string& final_path) {
  const std::filesystem::path p(final_path);
  const std::string prefix = "." + p.filename().string() + ".tmp.";
  std::error_code ec;
  for (const auto& entry : std::filesystem::directory_iterator(parent_dir(final_path), ec)) {
    const std::string n = entry.path().filename().string();
    if (n.size() <= prefix.size() || n.compare(0, prefix.size(), prefix) != 0) continue;
    const std::string tail = n.substr(prefix.size());
    if (!std::all_of(tail.begin(), tail.end(), [](char c) { return c >= '0' && c <= '9'; })) continue;
    const long pid = std::strtol(tail.c_str(), nullptr, 10);
    if (pid == static_cast<long>(::getpid())) continue;
    if (::kill(static_cast<pid_t>(pid), 0) == -1 && errno == ESRCH) std::filesystem::remove(entry.path(), ec);
  }
}

hid_t file_access_plist() {
  hid_t fapl = H5Pcreate(H5P_FILE_ACCESS);
  // Close every object with the file: a file that is renamed into place must be complete, and a
  // handle someone forgot would otherwise keep it open past the fsync.
  H5Pset_fclose_degree(fapl, H5F_CLOSE_STRONG);
  // The 1.10 file format: checksums on the superblock, object headers, group storage and chunk
  // indexes, so that damaged metadata is refused by the library instead of being followed. Capped at
  // 1.10, so that every HDF5 from 1.10 on (h5py, ParaView) reads what we write.
#if H5_VERSION_GE(1, 10, 2)
  H5Pset_libver_bounds(fapl, H5F_LIBVER_V110, H5F_LIBVER_V110);
#else
  H5Pset_libver_bounds(fapl, H5F_LIBVER_LATEST, H5F_LIBVER_LATEST);
#endif
#if H5_VERSION_GE(1, 10, 7)
  // Atomic renames, not locks, keep readers and writers apart; locks fail on some network file
  // systems and would turn a readable file into an error.
  H5Pset_file_locking(fapl, false, true);
#endif
  return fapl;
}

}  // namespace

std::string shape_str(const Shape& s) {
  if (s.empty()) return "[]";
  std::string out;
  for (std::int64_t v : s) out += v == kAny ? std::string("[*]") : "[" + std::to_string(v) + "]";
  return out;
}

// ---- Handle -----------------------------------------------------------------------------------------

Handle::Handle(const Handle& o) : id_(o.id_) {
  if (id_ >= 0) H5Iinc_ref(id_);
}
Handle& Handle::operator=(const Handle& o) {
  if (this != &o) {
    reset();
    id_ = o.id_;
    if (id_ >= 0) H5Iinc_ref(id_);
  }
  return *this;
}
Handle& Handle::operator=(Handle&& o) noexcept {
  if (this != &o) {
    reset();
    id_ = o.id_;
    o.id_ = -1;
  }
  return *this;
}
Handle::~Handle() { reset(); }
void Handle::reset() {
  // After a strong file close the id is already gone; H5Idec_ref then fails quietly (errors are
  // silenced), which is what we want.
  if (id_ >= 0 && H5Iis_valid(id_) > 0) H5Idec_ref(id_);
  id_ = -1;
}

// ---- Object: attributes ---------------------------------------------------------------------------------

std::string Object::where(const std::string& attr) const { return path_ + "@" + attr; }

bool Object::has_attr(const std::string& name) const { return H5Aexists(h_.id(), name.c_str()) > 0; }

namespace {

void write_attr_raw(const Object& o, hid_t obj, const std::string& name, hid_t ftype, hid_t space, hid_t mtype,
                    const void* data) {
  if (H5Aexists(obj, name.c_str()) > 0 && H5Adelete(obj, name.c_str()) < 0)
    write_fail(o.file(), o.where(name), "replace attribute");
  Tmp a(H5Acreate2(obj, name.c_str(), ftype, space, H5P_DEFAULT, H5P_DEFAULT));
  if (a < 0) write_fail(o.file(), o.where(name), "create attribute");
  if (H5Awrite(a, mtype, data) < 0) write_fail(o.file(), o.where(name), "write attribute");
}

template <class T> void write_scalar_attr(const Object& o, hid_t obj, const std::string& name, T v) {
  Tmp sp(H5Screate(H5S_SCALAR));
  write_attr_raw(o, obj, name, file_type<T>(), sp, mem_type<T>(), &v);
}

// Opens an attribute for reading or throws the InputError every reader wants.
hid_t open_attr(const Object& o, hid_t obj, const std::string& name) {
  if (H5Aexists(obj, name.c_str()) <= 0) {
    H5Eclear2(H5E_DEFAULT);
    throw InputError(o.file(), o.where(name), "an attribute", "none there");
  }
  hid_t a = H5Aopen(obj, name.c_str(), H5P_DEFAULT);
  if (a < 0) throw InputError(o.file(), o.where(name), "a readable attribute", h5_cause());
  return a;
}

}  // namespace

void Object::write_attr(const std::string& name, double v) const { write_scalar_attr(*this, h_.id(), name, v); }
void Object::write_attr(const std::string& name, std::int32_t v) const { write_scalar_attr(*this, h_.id(), name, v); }
void Object::write_attr(const std::string& name, std::int64_t v) const { write_scalar_attr(*this, h_.id(), name, v); }
void Object::write_attr(const std::string& name, std::uint64_t v) const { write_scalar_attr(*this, h_.id(), name, v); }

void Object::write_attr(const std::string& name, const std::string& v) const {
  Tmp t(fixed_string_type(v.size()));
  Tmp sp(H5Screate(H5S_SCALAR));
  std::string buf = v;
  buf.push_back('\0');
  write_attr_raw(*this, h_.id(), name, t, sp, t, buf.data());
}

void Object::write_attr_vlen(const std::string& name, const std::string& v) const {
  Tmp t(H5Tcopy(H5T_C_S1));
  H5Tset_size(t, H5T_VARIABLE);
  H5Tset_cset(t, H5T_CSET_ASCII);
  Tmp sp(H5Screate(H5S_SCALAR));
  const char* p = v.c_str();
  write_attr_raw(*this, h_.id(), name, t, sp, t, &p);
}

void Object::write_attr(const std::string& name, const std::vector<std::int32_t>& v) const {
  Tmp sp(make_space(Shape{static_cast<std::int64_t>(v.size())}));
  write_attr_raw(*this, h_.id(), name, H5T_STD_I32LE, sp, H5T_NATIVE_INT32, v.data());
}

void Object::write_attr(const std::string& name, const std::vector<std::string>& v) const {
  std::size_t w = 0;
  for (const std::string& s : v) w = std::max(w, s.size());
  Tmp t(fixed_string_type(w));
  const std::size_t stride = std::max<std::size_t>(1, w + 1);
  std::vector<char> buf(stride * v.size(), '\0');
  for (std::size_t i = 0; i < v.size(); ++i) std::memcpy(buf.data() + i * stride, v[i].data(), v[i].size());
  Tmp sp(make_space(Shape{static_cast<std::int64_t>(v.size())}));
  write_attr_raw(*this, h_.id(), name, t, sp, t, buf.data());
}

template <class T> T Object::read_attr(const std::string& name) const {
  static_assert(kSupported<T>);
  Tmp a(open_attr(*this, h_.id(), name));
  Tmp t(H5Aget_type(a));
  Tmp sp(H5Aget_space(a));
  if (!type_matches<T>(t)) throw InputError(file(), where(name), "a " + type_name<T>() + " value", describe_type(t));
  if (H5Sget_simple_extent_npoints(sp) != 1)
    throw InputError(file(), where(name), "a single value", "shape " + shape_str(space_shape(sp)));
  T v{};
  if (H5Aread(a, mem_type<T>(), &v) < 0) throw InputError(file(), where(name), "a readable value", h5_cause());
  return v;
}
template double Object::read_attr<double>(const std::string&) const;
template std::int32_t Object::read_attr<std::int32_t>(const std::string&) const;
template std::int64_t Object::read_attr<std::int64_t>(const std::string&) const;
template std::uint64_t Object::read_attr<std::uint64_t>(const std::string&) const;
template std::uint8_t Object::read_attr<std::uint8_t>(const std::string&) const;

namespace {

// Reads a scalar string from an attribute or dataset of string type, fixed or variable length.
template <class ReadFn>
std::string read_string_value(const std::string& file, const std::string& where, hid_t type, hid_t space,
                              ReadFn&& read) {
  if (H5Tget_class(type) != H5T_STRING) throw InputError(file, where, "a string", describe_type(type));
  if (H5Sget_simple_extent_npoints(space) != 1)
    throw InputError(file, where, "a single string", "shape " + shape_str(space_shape(space)));
  // Memory types copy the stored character set: HDF5 has no conversion between ASCII and UTF-8.
  if (H5Tis_variable_str(type) > 0) {
    Tmp mt(H5Tcopy(H5T_C_S1));
    H5Tset_size(mt, H5T_VARIABLE);
    H5Tset_cset(mt, H5Tget_cset(type));
    char* p = nullptr;
    if (read(mt.id, &p) < 0) throw InputError(file, where, "a readable string", h5_cause());
    std::string s = p ? p : "";
    H5free_memory(p);
    return s;
  }
  const std::size_t n = H5Tget_size(type);
  Tmp mt(H5Tcopy(H5T_C_S1));
  H5Tset_size(mt, n);
  H5Tset_strpad(mt, H5T_STR_NULLPAD);
  H5Tset_cset(mt, H5Tget_cset(type));
  std::vector<char> buf(n + 1, '\0');
  if (read(mt.id, buf.data()) < 0) throw InputError(file, where, "a readable string", h5_cause());
  return std::string(buf.data(), strnlen(buf.data(), n));
}

}  // namespace

std::string Object::read_attr_string(const std::string& name) const {
  Tmp a(open_attr(*this, h_.id(), name));
  Tmp t(H5Aget_type(a));
  Tmp sp(H5Aget_space(a));
  return read_string_value(file(), where(name), t, sp, [&](hid_t mt, void* buf) { return H5Aread(a, mt, buf); });
}

std::vector<std::int32_t> Object::read_attr_i32s(const std::string& name) const {
  Tmp a(open_attr(*this, h_.id(), name));
  Tmp t(H5Aget_type(a));
  Tmp sp(H5Aget_space(a));
  if (!type_matches<std::int32_t>(t)) throw InputError(file(), where(name), "int32 values", describe_type(t));
  const Shape s = space_shape(sp);
  if (s.size() != 1) throw InputError(file(), where(name), "a 1-D array", "shape " + shape_str(s));
  std::vector<std::int32_t> v(static_cast<std::size_t>(s[0]));
  if (!v.empty() && H5Aread(a, H5T_NATIVE_INT32, v.data()) < 0)
    throw InputError(file(), where(name), "readable values", h5_cause());
  return v;
}

namespace {
herr_t attr_name_cb(hid_t, const char* name, const H5A_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}
}  // namespace

std::vector<std::string> Object::attr_names() const {
  std::vector<std::string> out;
  hsize_t idx = 0;
  if (H5Aiterate2(h_.id(), H5_INDEX_NAME, H5_ITER_INC, &idx, attr_name_cb, &out) < 0)
    throw InputError(file(), path(), "readable attributes", h5_cause());
  std::sort(out.begin(), out.end());
  return out;
}

// ---- Group --------------------------------------------------------------------------------------------

std::string Group::child_path(const std::string& name) const { return join_path(path_, name); }

bool Group::exists(const std::string& name) const {
  if (name.empty()) return false;
  std::size_t pos = 0;
  while (true) {
    const std::size_t next = name.find('/', pos);
    const std::string prefix = name.substr(0, next);
    if (!prefix.empty() && H5Lexists(h_.id(), prefix.c_str(), H5P_DEFAULT) <= 0) {
      H5Eclear2(H5E_DEFAULT);
      return false;
    }
    if (next == std::string::npos) break;
    pos = next + 1;
  }
  // A dangling soft link exists as a link but not as an object.
  const htri_t ok = H5Oexists_by_name(h_.id(), name.c_str(), H5P_DEFAULT);
  H5Eclear2(H5E_DEFAULT);
  return ok > 0;
}

Group Group::create_group(const std::string& name) const {
  Tmp gcpl(H5Pcreate(H5P_GROUP_CREATE));
  H5Pset_obj_track_times(gcpl, false);
  hid_t g = H5Gcreate2(h_.id(), name.c_str(), H5P_DEFAULT, gcpl, H5P_DEFAULT);
  if (g < 0) write_fail(file(), child_path(name), "create group");
  return Group(Handle(g), file_, child_path(name));
}

Group Group::open_group(const std::string& name) const {
  if (!exists(name)) throw InputError(file(), child_path(name), "a group", "none there");
  hid_t g = H5Gopen2(h_.id(), name.c_str(), H5P_DEFAULT);
  if (g < 0) throw InputError(file(), child_path(name), "a group", h5_cause());
  return Group(Handle(g), file_, child_path(name));
}

Group Group::require_group(const std::string& name) const {
  return exists(name) ? open_group(name) : create_group(name);
}

Object Group::open(const std::string& name) const {
  if (!exists(name)) throw InputError(file(), child_path(name), "an object", "none there");
  hid_t o = H5Oopen(h_.id(), name.c_str(), H5P_DEFAULT);
  if (o < 0) throw InputError(file(), child_path(name), "a readable object", h5_cause());
  return Object(Handle(o), file_, child_path(name));
}

void Group::remove(const std::string& name) const {
  if (H5Ldelete(h_.id(), name.c_str(), H5P_DEFAULT) < 0) write_fail(file(), child_path(name), "remove link");
}

namespace {
herr_t link_name_cb(hid_t, const char* name, const H5L_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}

std::vector<std::string> link_names(hid_t id, const std::string& file, const std::string& path) {
  std::vector<std::string> out;
  hsize_t idx = 0;
  if (H5Literate(id, H5_INDEX_NAME, H5_ITER_INC, &idx, link_name_cb, &out) < 0)
    throw InputError(file, path, "a readable group", h5_cause());
  return out;
}
}  // namespace

std::vector<std::string> Group::children() const { return link_names(h_.id(), file(), path()); }

void Group::check_count(const std::string& name, std::size_t n, const Shape& shape) const {
  if (count_of(shape) != static_cast<std::int64_t>(n))
    throw Error(file() + ": " + child_path(name) + ": shape " + shape_str(shape) + " does not hold " +
                std::to_string(n) + " values");
}

template <class T> Object Group::write(const std::string& name, const T* data, const Shape& shape) const {
  static_assert(kSupported<T>);
  for (std::int64_t v : shape)
    if (v < 0) throw Error(file() + ": " + child_path(name) + ": negative length in shape " + shape_str(shape));
  const std::int64_t n = count_of(shape);
  Tmp space(make_space(shape));
  Tmp dcpl(H5Pcreate(H5P_DATASET_CREATE));
  H5Pset_obj_track_times(dcpl, false);
  const std::size_t bytes = static_cast<std::size_t>(n) * sizeof(T);
  if (!shape.empty() && n > 0 && bytes >= kChunkThreshold) {
    // About 256 KiB per chunk, whole rows: large enough for deflate, small enough for the cache.
    std::int64_t row = 1;
    for (std::size_t k = 1; k < shape.size(); ++k) row *= shape[k];
    const std::int64_t rows = std::clamp<std::int64_t>((256 * 1024 / sizeof(T)) / std::max<std::int64_t>(row, 1),
                                                       1, shape[0]);
    std::vector<hsize_t> chunk(shape.begin(), shape.end());
    chunk[0] = static_cast<hsize_t>(rows);
    H5Pset_chunk(dcpl, static_cast<int>(chunk.size()), chunk.data());
    if (deflate_available()) {
      H5Pset_shuffle(dcpl);
      // Level 1: rolling checkpoints are written while the run waits; higher levels gain little on
      // floating-point data.
      H5Pset_deflate(dcpl, 1);
    }
    H5Pset_fletcher32(dcpl);
  }
  Tmp ds(H5Dcreate2(h_.id(), name.c_str(), file_type<T>(), space, H5P_DEFAULT, dcpl, H5P_DEFAULT));
  if (ds < 0) write_fail(file(), child_path(name), "create dataset");
  if (n > 0 && H5Dwrite(ds, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, data) < 0)
    write_fail(file(), child_path(name), "write dataset");
  H5Iinc_ref(ds);
  return Object(Handle(ds.id), file_, child_path(name));
}

Object Group::write_string(const std::string& name, const std::string& s) const {
  Tmp t(fixed_string_type(s.size()));
  Tmp sp(H5Screate(H5S_SCALAR));
  Tmp dcpl(H5Pcreate(H5P_DATASET_CREATE));
  H5Pset_obj_track_times(dcpl, false);
  Tmp ds(H5Dcreate2(h_.id(), name.c_str(), t, sp, H5P_DEFAULT, dcpl, H5P_DEFAULT));
  if (ds < 0) write_fail(file(), child_path(name), "create dataset");
  std::string buf = s;
  buf.push_back('\0');
  if (H5Dwrite(ds, t, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) < 0)
    write_fail(file(), child_path(name), "write dataset");
  H5Iinc_ref(ds);
  return Object(Handle(ds.id), file_, child_path(name));
}

namespace {
hid_t open_dataset(const Group& g, hid_t gid, const std::string& name, const std::string& path) {
  if (!g.exists(name)) throw InputError(g.file(), path, "a dataset", "none there");
  hid_t ds = H5Dopen2(gid, name.c_str(), H5P_DEFAULT);
  if (ds < 0) throw InputError(g.file(), path, "a dataset", h5_cause());
  return ds;
}
}  // namespace

Shape Group::shape(const std::string& name) const {
  Tmp ds(open_dataset(*this, h_.id(), name, child_path(name)));
  Tmp sp(H5Dget_space(ds));
  return space_shape(sp);
}

template <class T> std::vector<T> Group::read(const std::string& name, const Shape& expected, Shape* got) const {
  static_assert(kSupported<T>);
  const std::string p = child_path(name);
  Tmp ds(open_dataset(*this, h_.id(), name, p));
  Tmp sp(H5Dget_space(ds));
  Tmp t(H5Dget_type(ds));
  const Shape s = space_shape(sp);
  bool ok = s.size() == expected.size();
  for (std::size_t k = 0; ok && k < s.size(); ++k) ok = expected[k] == kAny || expected[k] == s[k];
  if (!ok) throw InputError(file(), p, "shape " + shape_str(expected), "shape " + shape_str(s));
  if (!type_matches<T>(t)) throw InputError(file(), p, type_name<T>() + " data", describe_type(t) + " data");
  if (got) *got = s;
  std::vector<T> v(static_cast<std::size_t>(count_of(s)));
  if (!v.empty() && H5Dread(ds, mem_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0)
    throw InputError(file(), p, "readable data", h5_cause());
  return v;
}

template <class T> T Group::read_scalar(const std::string& name) const { return read<T>(name, Shape{})[0]; }

std::string Group::read_string(const std::string& name) const {
  const std::string p = child_path(name);
  Tmp ds(open_dataset(*this, h_.id(), name, p));
  Tmp sp(H5Dget_space(ds));
  Tmp t(H5Dget_type(ds));
  return read_string_value(file(), p, t, sp,
                           [&](hid_t mt, void* buf) { return H5Dread(ds, mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf); });
}

#define PILEBED_H5_INSTANTIATE(T)                                                                        \
  template Object Group::write<T>(const std::string&, const T*, const Shape&) const;                    \
  template std::vector<T> Group::read<T>(const std::string&, const Shape&, Shape*) const;              \
  template T Group::read_scalar<T>(const std::string&) const;
PILEBED_H5_INSTANTIATE(double)
PILEBED_H5_INSTANTIATE(std::int32_t)
PILEBED_H5_INSTANTIATE(std::int64_t)
PILEBED_H5_INSTANTIATE(std::uint64_t)
PILEBED_H5_INSTANTIATE(std::uint8_t)
#undef PILEBED_H5_INSTANTIATE

// ---- content digests ----------------------------------------------------------------------------------

namespace {

// More than any checkpoint of the study scale holds by far; a damaged header that claims more is
// refused before memory is asked for it.
constexpr std::uint64_t kMaxDigestBytes = std::uint64_t{1} << 33;

void add_u64(Digester& d, std::uint64_t v) { d.add(&v, sizeof v); }

// The type (class, size, sign, byte order, string padding and character set) and the shape.
void add_type_and_shape(Digester& d, hid_t t, const Shape& shape) {
  d.add(describe_type(t));
  add_u64(d, static_cast<std::uint64_t>(H5Tget_order(t) + 8));
  if (H5Tget_class(t) == H5T_STRING) {
    add_u64(d, static_cast<std::uint64_t>(H5Tis_variable_str(t) > 0));
    add_u64(d, static_cast<std::uint64_t>(H5Tget_strpad(t) + 8));
    add_u64(d, static_cast<std::uint64_t>(H5Tget_cset(t) + 8));
  }
  add_u64(d, shape.size());
  for (std::int64_t v : shape) add_u64(d, static_cast<std::uint64_t>(v));
}

// The values of an attribute or dataset, read without conversion. `read(mem_type, buffer)` reads
// them all.
void add_values(Digester& d, const std::string& file, const std::string& where, hid_t t, const Shape& shape,
                const std::function<herr_t(hid_t, void*)>& read) {
  const std::uint64_t n = static_cast<std::uint64_t>(count_of(shape));
  if (n == 0) return;
  const H5T_class_t c = H5Tget_class(t);
  if (c == H5T_STRING && H5Tis_variable_str(t) > 0) {
    if (n > kMaxDigestBytes / sizeof(char*)) throw InputError(file, where, "a plausible size", std::to_string(n) + " strings");
    Tmp mt(H5Tcopy(H5T_C_S1));
    H5Tset_size(mt, H5T_VARIABLE);
    H5Tset_cset(mt, H5Tget_cset(t));
    std::vector<char*> p(n, nullptr);
    if (read(mt, p.data()) < 0) throw InputError(file, where, "readable strings", h5_cause());
    for (char* q : p) {
      const std::string v = q ? q : "";
      add_u64(d, v.size());
      d.add(v);
      H5free_memory(q);
    }
    return;
  }
  // Only the classes this wrapper writes; a compound could hide pointers (variable-length members).
  if (c != H5T_INTEGER && c != H5T_FLOAT && c != H5T_STRING)
    throw InputError(file, where, "values of a fixed-size type", describe_type(t));
  const std::uint64_t sz = H5Tget_size(t);
  if (sz == 0 || n > kMaxDigestBytes / sz)
    throw InputError(file, where, "a plausible size", std::to_string(n) + " values of " + std::to_string(sz) + " bytes");
  std::vector<unsigned char> buf(static_cast<std::size_t>(n * sz));
  Tmp mt(H5Tcopy(t));  // the stored type: no conversion, the bytes as they are in the file
  if (read(mt, buf.data()) < 0) throw InputError(file, where, "readable values", h5_cause());
  d.add(buf.data(), buf.size());
}

void add_attrs(Digester& d, const Object& o, hid_t id) {
  for (const std::string& name : o.attr_names()) {
    if (name == kDigestAttr) continue;
    Tmp a(open_attr(o, id, name));
    Tmp t(H5Aget_type(a));
    Tmp sp(H5Aget_space(a));
    if (t < 0 || sp < 0) throw InputError(o.file(), o.where(name), "a readable attribute", h5_cause());
    const Shape shape = space_shape(sp);
    add_u64(d, name.size());
    d.add(name);
    add_type_and_shape(d, t, shape);
    add_values(d, o.file(), o.where(name), t, shape, [&](hid_t mt, void* buf) { return H5Aread(a, mt, buf); });
  }
}

// Every object of the tree under g, g first, then each child in name order (groups depth first).
void walk_tree(const Group& g, int depth, const std::function<void(const Object&)>& f) {
  // Our trees are four levels deep; a damaged file can link a group into itself.
  if (depth > 32) throw InputError(g.file(), g.path(), "a tree of groups at most 32 deep", "a deeper tree (a cycle?)");
  f(g);
  for (const std::string& name : g.children()) {
    const Object o = g.open(name);
    if (o.is_group()) walk_tree(g.open_group(name), depth + 1, f);
    else f(o);
  }
}

}  // namespace

bool Object::is_group() const { return H5Iget_type(h_.id()) == H5I_GROUP || H5Iget_type(h_.id()) == H5I_FILE; }

std::string Object::content_digest() const {
  Digester d;
  const H5I_type_t kind = H5Iget_type(h_.id());
  if (kind == H5I_DATASET) {
    Tmp t(H5Dget_type(h_.id()));
    Tmp sp(H5Dget_space(h_.id()));
    if (t < 0 || sp < 0) throw InputError(file(), path(), "a readable dataset", h5_cause());
    const Shape shape = space_shape(sp);
    d.add("dataset");
    add_type_and_shape(d, t, shape);
    add_values(d, file(), path(), t, shape, [&](hid_t mt, void* buf) {
      return H5Dread(h_.id(), mt, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf);
    });
  } else if (kind == H5I_GROUP || kind == H5I_FILE) {
    // Its members by name: a removed, added or renamed member changes the group's digest.
    d.add("group");
    for (const std::string& name : link_names(h_.id(), file(), path())) {
      add_u64(d, name.size());
      d.add(name);
    }
  } else {
    throw InputError(file(), path(), "a group or a dataset", "an HDF5 object of another kind");
  }
  add_attrs(d, *this, h_.id());
  return d.hex();
}

void seal_tree(const Group& g) {
  walk_tree(g, 0, [](const Object& o) { o.write_attr(kDigestAttr, o.content_digest()); });
}

void verify_object(const Object& o) {
  if (!o.has_attr(kDigestAttr))
    throw InputError(o.file(), o.where(kDigestAttr), "the content digest of " + o.path(), "none there");
  const std::string stored = o.read_attr_string(kDigestAttr);
  const std::string got = o.content_digest();
  if (got != stored)
    throw InputError(o.file(), o.path(), "content with the digest stored beside it (" + stored + ")",
                     "content with digest " + got + ": the file is damaged");
}

void verify_tree(const Group& g) { walk_tree(g, 0, verify_object); }

// ---- File ---------------------------------------------------------------------------------------------

bool is_hdf5(const std::string& path) {
  silence();
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0 || !S_ISREG(st.st_mode)) return false;
  const htri_t r = H5Fis_hdf5(path.c_str());
  H5Eclear2(H5E_DEFAULT);
  return r > 0;
}

File File::create(const std::string& path) {
  silence();
  Tmp fapl(file_access_plist());
  Tmp fcpl(H5Pcreate(H5P_FILE_CREATE));
  H5Pset_obj_track_times(fcpl, false);
  hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, fcpl, fapl);
  if (f < 0) throw Error(path + ": cannot create HDF5 file (" + h5_cause() + ")");
  Handle fh(f);
  hid_t root = H5Gopen2(f, "/", H5P_DEFAULT);
  if (root < 0) throw Error(path + ": cannot open the root group (" + h5_cause() + ")");
  return File(std::move(fh), Handle(root), std::make_shared<const std::string>(path));
}

File File::create_in_memory(const std::string& name) {
  silence();
  Tmp fapl(file_access_plist());
  // No backing store: HDF5 never touches the disk, so it never meets an I/O error (HDF5 1.10 leaves a
  // dataset whose flush failed half-closed, and its exit handler then crashes on it).
  if (H5Pset_fapl_core(fapl, 16 << 20, false) < 0) throw Error(name + ": cannot set up an in-memory HDF5 file (" + h5_cause() + ")");
  Tmp fcpl(H5Pcreate(H5P_FILE_CREATE));
  H5Pset_obj_track_times(fcpl, false);
  H5Pset_userblock(fcpl, kSealBytes);  // room for the seal (AtomicFile::commit)
  hid_t f = H5Fcreate(name.c_str(), H5F_ACC_TRUNC, fcpl, fapl);
  if (f < 0) throw Error(name + ": cannot create an in-memory HDF5 file (" + h5_cause() + ")");
  Handle fh(f);
  hid_t root = H5Gopen2(f, "/", H5P_DEFAULT);
  if (root < 0) throw Error(name + ": cannot open the root group (" + h5_cause() + ")");
  return File(std::move(fh), Handle(root), std::make_shared<const std::string>(name));
}

std::vector<unsigned char> File::image() const {
  flush();
  const ssize_t n = H5Fget_file_image(file_h_.id(), nullptr, 0);
  if (n < 0) write_fail(file(), "/", "take the file image");
  std::vector<unsigned char> buf(static_cast<std::size_t>(n));
  if (n > 0 && H5Fget_file_image(file_h_.id(), buf.data(), buf.size()) != n) write_fail(file(), "/", "take the file image");
  // HDF5 1.10 clears the superblock's status flags in the image after checksumming it, so a version 2
  // or 3 superblock comes out with a stale checksum and the file would not open. Its checksum is
  // computed again over the same fields (signature to root object header address), with HDF5's own
  // metadata checksum.
  if (buf.size() >= 12 && (buf[8] == 2 || buf[8] == 3)) {
    const std::size_t len = 12 + 4 * static_cast<std::size_t>(buf[9]);
    if (buf.size() >= len + 4) {
      const std::uint32_t c = H5_checksum_metadata(buf.data(), len, 0);
      for (int i = 0; i < 4; ++i) buf[len + i] = static_cast<unsigned char>(c >> (8 * i));  // little-endian
    }
  }
  return buf;
}

File File::open_read(const std::string& path) { return open_existing(path, H5F_ACC_RDONLY); }
File File::open_rw(const std::string& path) { return open_existing(path, H5F_ACC_RDWR); }

File File::open_existing(const std::string& path, unsigned flags) {
  silence();
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) throw InputError(path, "file", "an existing HDF5 file", std::strerror(errno));
  if (S_ISDIR(st.st_mode)) throw InputError(path, "file", "an HDF5 file", "a folder");
  const htri_t is = H5Fis_hdf5(path.c_str());
  if (is <= 0) {
    const std::string cause = is < 0 ? h5_cause() : std::string("no HDF5 signature");
    throw InputError(path, "file", "an HDF5 file", "not HDF5 (" + cause + ")");
  }
  H5Eclear2(H5E_DEFAULT);
  Tmp fapl(file_access_plist());
  hid_t f = H5Fopen(path.c_str(), flags, fapl);
  if (f < 0) throw InputError(path, "file", "a complete, readable HDF5 file", h5_cause());
  Handle fh(f);
  hid_t root = H5Gopen2(f, "/", H5P_DEFAULT);
  if (root < 0) throw InputError(path, "/", "a readable root group", h5_cause());
  return File(std::move(fh), Handle(root), std::make_shared<const std::string>(path));
}

void File::flush() const {
  if (file_h_.valid() && H5Fflush(file_h_.id(), H5F_SCOPE_GLOBAL) < 0) write_fail(file(), "/", "flush");
}

void File::close() {
  if (!file_h_.valid()) return;
  h_.reset();
  const hid_t f = file_h_.release();
  if (H5Fclose(f) < 0) write_fail(file(), "/", "close");
}

namespace {
struct ListCtx {
  hid_t root;
  std::vector<std::string>* out;
};
herr_t list_cb(hid_t, const char* name, const H5L_info_t* info, void* data) {
  auto* ctx = static_cast<ListCtx*>(data);
  const std::string path = std::string("/") + name;
  ctx->out->push_back(path);
  if (info->type != H5L_TYPE_HARD) return 0;
  hid_t o = H5Oopen(ctx->root, name, H5P_DEFAULT);
  if (o < 0) return -1;
  std::vector<std::string> attrs;
  hsize_t idx = 0;
  H5Aiterate2(o, H5_INDEX_NAME, H5_ITER_INC, &idx, attr_name_cb, &attrs);
  H5Oclose(o);
  for (const std::string& a : attrs) ctx->out->push_back(path + "@" + a);
  return 0;
}
}  // namespace

std::vector<std::string> File::list_contents() const {
  std::vector<std::string> out;
  for (const std::string& a : attr_names()) out.push_back("/@" + a);
  ListCtx ctx{h_.id(), &out};
  if (H5Lvisit(h_.id(), H5_INDEX_NAME, H5_ITER_INC, list_cb, &ctx) < 0)
    throw InputError(file(), "/", "a readable file tree", h5_cause());
  std::sort(out.begin(), out.end());
  return out;
}

// ---- file seal ------------------------------------------------------------------------------------

namespace {

constexpr const char* kSealMagic = "pilebed file seal 1\n";

std::string seal_text(std::uint64_t size, const std::string& digest) {
  return std::string(kSealMagic) + "size " + std::to_string(size) + "\n" + "digest " + digest + "\n";
}

// The digest of the rest of a file, read with plain I/O from where it stands.
std::string digest_after_seal(std::FILE* f) {
  Digester d;
  std::vector<char> buf(1 << 20);
  std::size_t got;
  while ((got = std::fread(buf.data(), 1, buf.size(), f)) > 0) d.add(buf.data(), got);
  return d.hex();
}

}  // namespace

std::vector<unsigned char> sealed(const std::string& path, const std::vector<unsigned char>& hdf5_part) {
  static const unsigned char sig[8] = {0x89, 'H', 'D', 'F', '\r', '\n', 0x1a, '\n'};
  if (hdf5_part.size() < 8 || std::memcmp(hdf5_part.data(), sig, 8) != 0)
    throw Error(path + ": cannot seal the file: its HDF5 part does not start with the HDF5 signature");
  const std::string text = seal_text(kSealBytes + hdf5_part.size(), digest_bytes(hdf5_part.data(), hdf5_part.size()));
  std::vector<unsigned char> out(kSealBytes, 0);
  std::memcpy(out.data(), text.data(), text.size());
  out.insert(out.end(), hdf5_part.begin(), hdf5_part.end());
  return out;
}

Seal check_seal(const std::string& path, const std::string& root) {
  std::FILE* f = std::fopen(path.c_str(), "rb");
  if (!f) return Seal::absent;  // the opener says why
  std::string head(kSealBytes, '\0');
  const std::size_t n = std::fread(head.data(), 1, kSealBytes, f);
  const std::size_t magic = std::strlen(kSealMagic);
  if (n < magic || head.compare(0, magic, kSealMagic) != 0) {
    std::fclose(f);
    return Seal::absent;
  }
  unsigned long long size = 0;
  char digest[64] = "";
  const bool parsed = std::sscanf(head.c_str() + magic, "size %llu\ndigest %63s", &size, digest) == 2;
  std::fseek(f, 0, SEEK_END);
  const long actual = std::ftell(f);
  std::string got;
  if (parsed && actual >= 0 && static_cast<unsigned long long>(actual) == size) {
    std::fseek(f, static_cast<long>(kSealBytes), SEEK_SET);
    got = digest_after_seal(f);
  }
  std::fclose(f);
  if (!parsed) throw InputError(path, "file seal", "a seal of the form \"size N, digest xxh64:…\"", "an unreadable one: the file is damaged");
  if (parsed && actual >= 0 && static_cast<unsigned long long>(actual) == size && got == digest) return Seal::intact;
  const std::string where = locate_damage(path, root);
  if (actual < 0 || static_cast<unsigned long long>(actual) != size)
    throw InputError(path, where.empty() ? std::string("file") : where, std::to_string(size) + " bytes, as its seal records",
                     std::to_string(actual) + " bytes: the file was cut short or changed, it is damaged");
  throw InputError(path, where.empty() ? std::string("file") : where,
                   "bytes matching the file's seal (" + std::string(digest) + ")",
                   "digest " + got + ": the file is damaged" +
                       (where.empty() ? std::string(" (HDF5 could not read far enough to name the object)") : ""));
}

void reseal_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path, "file", "a readable file");
  std::vector<unsigned char> bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  in.close();
  if (bytes.size() <= kSealBytes) throw InputError(path, "file", "a sealed file", "a file of " + std::to_string(bytes.size()) + " bytes");
  bytes = sealed(path, std::vector<unsigned char>(bytes.begin() + kSealBytes, bytes.end()));
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
  if (!out) throw Error(path + ": cannot write the new seal");
}

std::string locate_damage(const std::string& path, const std::string& root) {
  int fd[2];
  if (::pipe(fd) != 0) return {};
  std::fflush(nullptr);
  const pid_t pid = ::fork();
  if (pid < 0) {
    ::close(fd[0]);
    ::close(fd[1]);
    return {};
  }
  if (pid == 0) {
    // The child: HDF5 may crash or loop on damaged metadata, so this part runs where it cannot harm.
    ::close(fd[0]);
    for (int sig : {SIGSEGV, SIGBUS, SIGFPE, SIGILL, SIGABRT, SIGALRM}) std::signal(sig, SIG_DFL);
    // A few seconds, more for a big file: a damaged file can send HDF5 into a loop.
    struct stat st {};
    const long mb = ::stat(path.c_str(), &st) == 0 ? static_cast<long>(st.st_size >> 20) : 0;
    ::alarm(static_cast<unsigned>(3 + mb / 8));
    std::string found;
    try {
      const File f = File::open_read(path);
      if (root != "/") verify_object(f);  // the root's own attributes first
      verify_tree(root == "/" ? static_cast<const Group&>(f) : f.open_group(root.substr(1)));
    } catch (const InputError& e) {
      found = e.field();
    } catch (...) {
    }
    ssize_t w = ::write(fd[1], found.data(), found.size());
    (void)w;
    ::_exit(0);
  }
  ::close(fd[1]);
  std::string out;
  char buf[512];
  ssize_t k;
  while ((k = ::read(fd[0], buf, sizeof buf)) > 0) out.append(buf, static_cast<std::size_t>(k));
  ::close(fd[0]);
  int status = 0;
  ::waitpid(pid, &status, 0);
  if (!WIFEXITED(status) || WEXITSTATUS(status) != 0) return {};
  // The field of a digest error is the object's path; "<path>@xxh64" when its digest is missing.
  const std::size_t at = out.find('@');
  return at == std::string::npos ? out : out.substr(0, at);
}

// ---- safe output ----------------------------------------------------------------------------------

void check_output_path(const std::string& path) {
  if (path.empty()) throw InputError("(output)", "output path", "a file name", "an empty path");
  const std::string dir = parent_dir(path);
  struct stat st {};
  if (::stat(dir.c_str(), &st) != 0)
    throw InputError(path, "output folder", "an existing folder", "'" + dir + "' does not exist");
  if (!S_ISDIR(st.st_mode)) throw InputError(path, "output folder", "a folder", "'" + dir + "' is not a folder");
  if (::access(dir.c_str(), W_OK | X_OK) != 0)
    throw InputError(path, "output folder", "a writable folder", "'" + dir + "' is not writable");
  if (::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode))
    throw InputError(path, "output path", "a file name", "a folder of that name");
}

std::string temp_name_for(const std::string& final_path, long pid) {
  const std::filesystem::path p(final_path);
  const std::filesystem::path dir = p.parent_path();
  const std::string name = "." + p.filename().string() + ".tmp." + std::to_string(pid);
  return dir.empty() ? name : (dir / name).string();
}

namespace {

// Writes `n` bytes to `path` by the protocol of AtomicFile; errors name the final path.
void write_bytes_atomic(const std::string& path, const void* data, std::size_t n) {
  remove_stale_temps(path);
  const std::string tmp = temp_name_for(path, static_cast<long>(::getpid()));
  const std::string as = " (written as " + std::filesystem::path(tmp).filename().string() + ")";
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) throw Error(path + ": cannot create" + as + ": " + std::strerror(errno));
  const char* p = static_cast<const char*>(data);
  std::size_t off = 0;
  while (off < n) {
    const ssize_t k = ::write(fd, p + off, n - off);
    if (k < 0) {
      if (errno == EINTR) continue;
      const int err = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      throw Error(path + ": write failed after " + std::to_string(off) + " of " + std::to_string(n) + " bytes" + as +
                  ": " + std::strerror(err) + "; nothing was changed under this name");
    }
    off += static_cast<std::size_t>(k);
  }
  if (::fsync(fd) != 0) {
    const int err = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    throw Error(path + ": cannot flush to disk" + as + ": " + std::strerror(err));
  }
  if (::close(fd) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw Error(path + ": cannot close" + as + ": " + std::strerror(err));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int err = errno;
    ::unlink(tmp.c_str());
    throw Error(path + ": cannot rename the finished temporary file into place: " + std::strerror(err));
  }
  fsync_path(parent_dir(path), true);
}

}  // namespace

AtomicFile::AtomicFile(const std::string& final_path) : final_(final_path) {
  check_output_path(final_path);
  file_ = File::create_in_memory(final_path);
}

AtomicFile::~AtomicFile() {
  if (committed_) return;
  try {
    file_.close();
  } catch (...) {
    // Nothing to report: nothing is on disk before commit.
  }
}

void AtomicFile::commit() {
  if (committed_) return;
  committed_ = true;  // whatever happens below, nothing is left for the destructor
  // The image is the HDF5 part; its superblock already places it after the user block.
  const std::vector<unsigned char> bytes = sealed(final_, file_.image());
  file_.close();
  write_bytes_atomic(final_, bytes.data(), bytes.size());
}

void write_text_atomic(const std::string& path, const std::string& content) {
  check_output_path(path);
  write_bytes_atomic(path, content.data(), content.size());
}

}  // namespace pilebed::h5
