#pragma once
// A thin typed wrapper over the HDF5 C API (STYLE.md #7; OpenMC's hdf5_interface.h is the model):
// the rest of pilebed reads and writes attributes and datasets through these few calls and never
// sees an HDF5 type. Every failure becomes a pilebed error that names the file and the path:
// InputError for what is read (the file is the user's input), Error for what cannot be written.
//
// Conventions:
//  - arrays are row-major (C order), as HDF5 stores them: an [N][2] dataset of positions is the
//    vector x0 y0 x1 y1 ...;
//  - datasets are stored in little-endian standard types (F64LE, I32LE, ...) and a read requires
//    the stored class, size and signedness to match the requested type exactly: a checkpoint that
//    is to resume bit for bit must not pass through a silent conversion;
//  - bulk data (>= kChunkThreshold bytes) is chunked with shuffle + deflate (+ Fletcher-32, so a
//    damaged chunk is refused instead of read as numbers); small data is stored contiguously;
//  - objects carry no modification times, so two writes of the same state differ only where the
//    content differs (the `created` attribute of a checkpoint, say).
//
// Handles are reference counted by the library (H5Iinc_ref/H5Idec_ref): copying a Group or an
// Object is cheap and the last copy closes the id.
#include <cstdint>
#include <memory>
#include <string>
#include <type_traits>
#include <vector>

namespace pilebed::h5 {

// A dataset shape; in an expected shape, kAny stands for "any length".
using Shape = std::vector<std::int64_t>;
inline constexpr std::int64_t kAny = -1;
std::string shape_str(const Shape& s);  // "[12][2]", "[]" for a scalar

inline constexpr std::size_t kChunkThreshold = 4096;  // bytes

// The element types a dataset or attribute may hold.
template <class T>
inline constexpr bool kSupported =
    std::is_same_v<T, double> || std::is_same_v<T, std::int32_t> || std::is_same_v<T, std::int64_t> ||
    std::is_same_v<T, std::uint64_t> || std::is_same_v<T, std::uint8_t>;

// Owns one reference to an HDF5 id (stored as the 64-bit integer hid_t is).
class Handle {
 public:
  Handle() = default;
  explicit Handle(std::int64_t id) : id_(id) {}
  Handle(const Handle& o);
  Handle& operator=(const Handle& o);
  Handle(Handle&& o) noexcept : id_(o.id_) { o.id_ = -1; }
  Handle& operator=(Handle&& o) noexcept;
  ~Handle();
  std::int64_t id() const { return id_; }
  bool valid() const { return id_ >= 0; }
  void reset();
  std::int64_t release() {  // gives up ownership without closing
    const std::int64_t i = id_;
    id_ = -1;
    return i;
  }

 private:
  std::int64_t id_ = -1;
};

// Any named object (group or dataset): what carries attributes.
class Object {
 public:
  const std::string& file() const { return *file_; }
  const std::string& path() const { return path_; }

  bool has_attr(const std::string& name) const;
  // Writing an attribute replaces one of the same name.
  void write_attr(const std::string& name, double v) const;
  void write_attr(const std::string& name, std::int32_t v) const;
  void write_attr(const std::string& name, std::int64_t v) const;
  void write_attr(const std::string& name, std::uint64_t v) const;
  void write_attr(const std::string& name, const std::string& v) const;  // fixed-length, NUL-terminated
  void write_attr(const std::string& name, const char* v) const { write_attr(name, std::string(v)); }
  void write_attr_vlen(const std::string& name, const std::string& v) const;  // variable-length (H5MD units)
  void write_attr(const std::string& name, const std::vector<std::int32_t>& v) const;
  void write_attr(const std::string& name, const std::vector<std::string>& v) const;

  // Reads are strict: the attribute must exist (InputError naming path@name) and hold the type.
  template <class T> T read_attr(const std::string& name) const;  // double, int32, int64, uint64
  std::string read_attr_string(const std::string& name) const;   // fixed- or variable-length
  std::vector<std::int32_t> read_attr_i32s(const std::string& name) const;
  std::vector<std::string> attr_names() const;

  // For the schema test and the loaders: "<path>@<name>".
  std::string where(const std::string& attr) const;

  bool is_group() const;
  // The digest of what the object stores (see "Content digests" below): InputError naming the
  // path if it cannot be read.
  std::string content_digest() const;

 protected:
  Object() = default;
  Object(Handle h, std::shared_ptr<const std::string> file, std::string path)
      : h_(std::move(h)), file_(std::move(file)), path_(std::move(path)) {}
  Handle h_;
  std::shared_ptr<const std::string> file_;
  std::string path_;
  friend class Group;
};

class Group : public Object {
 public:
  Group() = default;
  // Relative names may be nested ("a/b"); a missing intermediate group is an error.
  Group create_group(const std::string& name) const;
  Group open_group(const std::string& name) const;  // InputError naming the path if missing
  Group require_group(const std::string& name) const;  // open or create
  Object open(const std::string& name) const;          // a dataset or group
  bool exists(const std::string& name) const;          // every link on the way must exist
  void remove(const std::string& name) const;           // unlink (tests that damage files use it)
  std::vector<std::string> children() const;            // link names, in name order

  // Datasets. The shape's product must equal the element count (Error otherwise).
  template <class T> Object write(const std::string& name, const T* data, const Shape& shape) const;
  template <class T> Object write(const std::string& name, const std::vector<T>& v) const {
    return write(name, v.data(), Shape{static_cast<std::int64_t>(v.size())});
  }
  template <class T> Object write(const std::string& name, const std::vector<T>& v, const Shape& shape) const {
    check_count(name, v.size(), shape);
    return write(name, v.data(), shape);
  }
  template <class T> Object write_scalar(const std::string& name, T v) const { return write(name, &v, Shape{}); }
  Object write_string(const std::string& name, const std::string& s) const;  // scalar fixed-length string

  // Reads a whole dataset, checking its rank and every fixed length of `expected`; the error names
  // file, path and expected shape. `got`, if given, receives the shape found.
  template <class T> std::vector<T> read(const std::string& name, const Shape& expected, Shape* got = nullptr) const;
  template <class T> T read_scalar(const std::string& name) const;
  std::string read_string(const std::string& name) const;
  Shape shape(const std::string& name) const;

 protected:
  Group(Handle h, std::shared_ptr<const std::string> file, std::string path)
      : Object(std::move(h), std::move(file), std::move(path)) {}
  void check_count(const std::string& name, std::size_t n, const Shape& shape) const;
  std::string child_path(const std::string& name) const;
  friend class File;
};

// An open HDF5 file; as a Group it is the root "/".
class File : public Group {
 public:
  // Creates (truncates) a file for writing. Error if it cannot.
  static File create(const std::string& path);
  // Opens an existing file: InputError if it is missing, not HDF5, truncated or unreadable.
  // Creates a file in memory only (`name` is for messages); image() gives its bytes.
  static File create_in_memory(const std::string& name);
  static File open_read(const std::string& path);
  static File open_rw(const std::string& path);
  File() = default;
  void flush() const;
  // The bytes of the whole file as it stands (flushed first): a complete HDF5 file.
  std::vector<unsigned char> image() const;
  // Closes the file and every object still open in it; the data is then in the OS's hands.
  void close();
  // Every link below the root ("/a/b") and every attribute ("/a/b@name", "/@name" for the root),
  // sorted; hard links are listed under each of their names.
  std::vector<std::string> list_contents() const;

 private:
  static File open_existing(const std::string& path, unsigned flags);
  File(Handle file, Handle root, std::shared_ptr<const std::string> name)
      : Group(std::move(root), std::move(name), "/"), file_h_(std::move(file)) {}
  Handle file_h_;
};

// ---- content digests ---------------------------------------------------------------------------------
//
// Fletcher-32 covers only chunked datasets; a restart also reads small datasets and attributes. A
// content digest covers all of it: for every object, its attributes in name order (name, type,
// shape, values as stored; the attribute kDigestAttr itself excluded) and, for a dataset, its type,
// shape and values as stored (little-endian, as written; variable-length strings by their
// characters). Values of other classes than the ones this wrapper writes (integer, float, string)
// are refused.

inline constexpr const char* kDigestAttr = "xxh64";

// A group's content is its attributes and the names of its members, so that a member removed,
// added or renamed changes the group's digest.

// Gives every object of the tree under g (g included) its content digest as attribute kDigestAttr.
void seal_tree(const Group& g);

// Checks one object against its kDigestAttr: InputError naming it if it has none or its content differs.
void verify_object(const Object& o);

// Checks every object of the tree against its kDigestAttr, g first, then each member in name order
// (groups depth first): InputError naming the first object that has none or whose content differs.
void verify_tree(const Group& g);

// ---- file seal ------------------------------------------------------------------------------------
//
// Every file written through AtomicFile begins with a 4 KiB HDF5 user block (which HDF5 and every HDF5
// tool skip) holding a seal in plain text: "pilebed file seal 1", the file's size, and the XXH64 digest
// of every byte after the block. A reader checks the seal with plain I/O before HDF5 parses anything,
// so no damaged byte reaches HDF5 (whose 1.10 parser can crash on damaged metadata).

inline constexpr std::size_t kSealBytes = 4096;
enum class Seal { absent, intact };

// The bytes of a sealed file: the seal block, then `hdf5_part` (an image made with a kSealBytes user
// block, which starts at the HDF5 signature). `path` is for messages.
std::vector<unsigned char> sealed(const std::string& path, const std::vector<unsigned char>& hdf5_part);

// `absent` for a file without a seal (not written by pilebed, or missing: the opener says why),
// `intact` when every byte matches it. Otherwise an InputError naming the file and, when it can be
// found, the first object under `root` whose content digest differs (located by reading the file in a
// child process, where a crash of HDF5 harms nothing).
Seal check_seal(const std::string& path, const std::string& root);

// A fresh seal over the file's current bytes: for tests and tools that change a sealed file on purpose
// (through the HDF5 API: the seal then no longer matches, as it should not).
void reseal_file(const std::string& path);

// The first object under `root` (the root's own attributes first) whose content differs from its
// content digest, or "" if the file cannot be read far enough to say; runs in a child process.
std::string locate_damage(const std::string& path, const std::string& root);

// Whether a file starts with the HDF5 signature (missing file: false).
bool is_hdf5(const std::string& path);

// ---- safe output ----------------------------------------------------------------------------------

// Refuses an output path whose folder is missing or not writable, or that names a folder: an
// InputError before any work is done.
void check_output_path(const std::string& path);

// Builds the file in memory (HDF5's core driver, no backing store), and on commit() writes its bytes
// to a temporary file beside the final one (".<name>.tmp.<pid>"), fsyncs it, renames it over the final
// name and fsyncs the folder. A process killed at any moment therefore leaves either the old file or the
// new one under the final name, never a part; a write that fails (a full disk, a file-size limit)
// removes the temporary file and throws an Error naming the final path, with the old file untouched.
// HDF5 itself never writes to disk here, so it never meets an I/O error. Destroyed without commit (an
// exception, say), nothing was written. Temporary files left by killed processes whose pid no longer
// runs are removed when the next writer of the same name commits.
class AtomicFile {
 public:
  explicit AtomicFile(const std::string& final_path);
  ~AtomicFile();
  AtomicFile(const AtomicFile&) = delete;
  AtomicFile& operator=(const AtomicFile&) = delete;
  File& file() { return file_; }
  const std::string& final_path() const { return final_; }
  void commit();

 private:
  std::string final_;
  File file_;
  bool committed_ = false;
};

// The same protocol for a text file (the XDMF sidecar).
void write_text_atomic(const std::string& path, const std::string& content);

// Temporary name used by AtomicFile for `final_path` and process `pid`.
std::string temp_name_for(const std::string& final_path, long pid);

}  // namespace pilebed::h5
