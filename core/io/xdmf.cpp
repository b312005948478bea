// The XDMF sidecar of a checkpoint (checkpoint.hpp, write_xdmf): what ParaView reads, pointing into the
// H5MD particles and into the contact and wall lines of the restart module.
#include <cstdio>
#include <filesystem>

#include "core/io/checkpoint_parts.hpp"

namespace pilebed {

std::string xdmf_path_for(const std::string& h5path) {
  std::filesystem::path p(h5path);
  p.replace_extension(".xdmf");
  return p.string();
}

namespace {

using h5::Group;
using h5::Shape;

std::string dims_str(const Shape& s) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) out += (i ? " " : "") + std::to_string(s[i]);
  return out;
}

// Builds the sidecar text. Indentation: collection 4, grids 6, their parts 8, data items 10+.
class Xdmf {
 public:
  explicit Xdmf(std::string h5name) : file_(std::move(h5name)) {}
  std::string text;

  // A dataset of the checkpoint; t: "f8", "i4" or "u1".
  std::string hdf(const std::string& path, const Shape& s, const std::string& t, int indent = 10) const {
    const char* nt = t == "f8" ? "NumberType=\"Float\" Precision=\"8\""
                     : t == "i4" ? "NumberType=\"Int\" Precision=\"4\""
                                 : "NumberType=\"UChar\" Precision=\"1\"";
    return pad(indent) + "<DataItem Dimensions=\"" + dims_str(s) + "\" " + nt + " Format=\"HDF\">" + file_ + ":" +
           path + "</DataItem>\n";
  }
  // The single frame of an H5MD value [1][N][...], selected as an [N][...] array.
  std::string frame(const std::string& path, const Shape& item) const {
    Shape full{1};
    full.insert(full.end(), item.begin(), item.end());
    std::string start, stride, count;
    for (std::size_t i = 0; i < full.size(); ++i) {
      const char* sep = i ? " " : "";
      start += sep + std::string("0");
      stride += sep + std::string("1");
      count += sep + std::to_string(full[i]);
    }
    return pad(10) + "<DataItem ItemType=\"HyperSlab\" Dimensions=\"" + dims_str(item) + "\" Type=\"HyperSlab\">\n" +
           pad(12) + "<DataItem Dimensions=\"3 " + std::to_string(full.size()) + "\" Format=\"XML\">" + start + " " +
           stride + " " + count + "</DataItem>\n" + hdf(path, full, "f8", 12) + pad(10) + "</DataItem>\n";
  }
  void grid(const std::string& name, const std::string& topology, const std::string& geometry) {
    text += pad(6) + "<Grid Name=\"" + name + "\" GridType=\"Uniform\">\n" + topology + pad(8) +
            "<Geometry GeometryType=\"XY\">\n" + geometry + pad(8) + "</Geometry>\n";
  }
  void attribute(const std::string& name, const char* type, const char* center, const std::string& item) {
    text += pad(8) + "<Attribute Name=\"" + name + "\" AttributeType=\"" + type + "\" Center=\"" + center + "\">\n" +
            item + pad(8) + "</Attribute>\n";
  }
  void end_grid() { text += pad(6) + "</Grid>\n"; }
  std::string polyline(const std::string& cells, std::int64_t n) const {
    return pad(8) + "<Topology TopologyType=\"Polyline\" NumberOfElements=\"" + std::to_string(n) +
           "\" NodesPerElement=\"2\">\n" + hdf(cells, {n, 2}, "i4") + pad(8) + "</Topology>\n";
  }
  static std::string pad(int n) { return std::string(static_cast<std::size_t>(n), ' '); }

 private:
  std::string file_;  // the checkpoint's name, relative to the sidecar
};

}  // namespace

std::string write_xdmf(const std::string& h5path) {
  const std::string xpath = xdmf_path_for(h5path);
  h5::check_output_path(xpath);
  const h5::Seal seal = h5::check_seal(h5path, "/pilebed");
  const h5::File f = h5::File::open_read(h5path);
  ckpt::check_header(f, h5path, seal);
  const Group m = f.open_group("pilebed");
  const double time = m.open_group("counters").read_attr<double>("time");
  const std::int64_t ne = f.open_group("particles/soil").shape("radius").at(0);
  const std::int64_t nl = m.open_group("contacts").shape("line_force").at(0);
  const std::int64_t ns = m.open_group("segments").shape("id").at(0);

  const std::string name = std::filesystem::path(h5path).filename().string();
  Xdmf x(name);
  char tbuf[40];
  std::snprintf(tbuf, sizeof tbuf, "%.17g", time);
  x.text = "<?xml version=\"1.0\" ?>\n<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n<!-- Written by pilebed from " + name +
           "; layout: results_schema/checkpoint.md -->\n<Xdmf Version=\"3.0\">\n  <Domain>\n"
           "    <Grid Name=\"pilebed\" GridType=\"Collection\" CollectionType=\"Spatial\">\n      <Time Value=\"" +
           std::string(tbuf) + "\"/>\n";
  if (ne > 0) {
    x.grid("particles",
           Xdmf::pad(8) + "<Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" + std::to_string(ne) +
               "\" NodesPerElement=\"1\"/>\n",
           x.frame("/particles/soil/position/value", {ne, 2}));
    x.attribute("velocity", "Vector", "Node", x.frame("/particles/soil/velocity/value", {ne, 2}));
    x.attribute("radius", "Scalar", "Node", x.hdf("/particles/soil/radius", {ne}, "f8"));
    x.attribute("material", "Scalar", "Node", x.hdf("/particles/soil/material", {ne}, "i4"));
    x.attribute("body", "Scalar", "Node", x.hdf("/particles/soil/body", {ne}, "i4"));
    x.attribute("species", "Scalar", "Node", x.hdf("/particles/soil/species", {ne}, "i4"));
    x.attribute("id", "Scalar", "Node", x.hdf("/particles/soil/id", {ne}, "i4"));
    x.end_grid();
  }
  if (nl > 0) {
    x.grid("contact_forces", x.polyline("/pilebed/contacts/line_cells", nl),
           x.hdf("/pilebed/contacts/line_points", {2 * nl, 2}, "f8"));
    x.attribute("force", "Scalar", "Cell", x.hdf("/pilebed/contacts/line_force", {nl}, "f8"));
    x.attribute("normal_force", "Scalar", "Cell", x.hdf("/pilebed/contacts/line_normal_force", {nl}, "f8"));
    x.attribute("kind", "Scalar", "Cell", x.hdf("/pilebed/contacts/line_kind", {nl}, "u1"));
    x.attribute("role", "Scalar", "Cell", x.hdf("/pilebed/contacts/line_role", {nl}, "u1"));
    x.end_grid();
  }
  if (ns > 0) {
    x.grid("walls", x.polyline("/pilebed/segments/line_cells", ns),
           x.hdf("/pilebed/segments/line_points", {2 * ns, 2}, "f8"));
    x.attribute("half_thickness", "Scalar", "Cell", x.hdf("/pilebed/segments/half_t", {ns}, "f8"));
    x.attribute("pile", "Scalar", "Cell", x.hdf("/pilebed/segments/pile", {ns}, "i4"));
    x.attribute("body", "Scalar", "Cell", x.hdf("/pilebed/segments/body", {ns}, "i4"));
    x.end_grid();
  }
  x.text += "    </Grid>\n  </Domain>\n</Xdmf>\n";
  h5::write_text_atomic(xpath, x.text);
  return xpath;
}

}  // namespace pilebed
