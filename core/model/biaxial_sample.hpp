#pragma once
// The sample of a virtual biaxial test (pilebed-biaxial): a rectangle of one layer of a deposited bed, cut
// where the piles meet it, between four rigid walls.
//
// The cut keeps every soil clump of the layer whose centroid lies in a window of
// biaxial.width_grains × biaxial.height_grains median grain sizes (the clump's longest extent, as D/d50
// counts it), centred on the chamber's axis (the pile axis) at biaxial.depth below the bed surface (0: the
// pile tip's depth, pile.install_depth) and moved up or down, if it must, to stay one grain size inside the
// layer. The clumps keep their positions and angles to the bit, so the sample has the bed's fabric and
// density; velocities start at zero and contacts without history (the tangential springs are rebuilt by the
// consolidation to sigma3, which the cut has unloaded).
//
// The walls: four kinematic bodies, each owning one capsule (radius wall_radius) laid along a side of the
// sample just touching its outermost element. Each capsule runs a quarter of the sample's size past both
// corners, so that the box stays closed while the platens move in and the side walls out. The walls have a
// material of their own: the layer's springs and dashpots with Coulomb coefficient biaxial.wall_friction
// (0: frictionless platens, the usual element test). Gravity is off: an element test measures the
// material, not the weight of the sample.
#include <array>
#include <cstdint>
#include <string>

#include <nlohmann/json.hpp>

#include "core/engine/world.hpp"
#include "core/model/scene.hpp"

namespace pilebed {

// Wall order everywhere: bottom platen, top platen, left side, right side.
enum BiaxialWall : int { kWallBottom = 0, kWallTop = 1, kWallLeft = 2, kWallRight = 3 };

struct BiaxialWalls {
  std::array<int, 4> body{};  // stable body ids of the four walls
  std::array<int, 4> seg{};   // their segment indices
  double radius = 0;          // capsule radius, m
  int material = -1;          // the walls' material id
};

struct BiaxialSample {
  World world;
  BiaxialWalls walls;
  std::string layer;           // "bearing" | "surface"
  int material = -1;           // the layer's material id
  double d50 = 0;              // median grain size of the bed, m
  double density = 0;          // grain density, kg/m^3
  double window_x0 = 0, window_x1 = 0, window_y0 = 0, window_y1 = 0;  // the cut, m (centroids inside)
  double layer_y0 = 0, layer_y1 = 0;  // the layer's bounds the window had to stay within, m
  std::int64_t grains = 0;
};

// Cuts the sample. `bed` is the bed's meta["bed"] (to_json(BedReport)); `world` the bed with the pile
// stages' material table already set (resolve_pile_materials); d50 its median grain size
// (median_particle_size). InputError naming `bed_file` for a bed whose
// meta lacks the layer or its material, and naming `scene_file` and the key for a window larger than the
// layer (biaxial.height_grains) or the chamber (biaxial.width_grains), or a depth outside the layer.
BiaxialSample cut_biaxial_sample(const World& world, const nlohmann::json& bed, const Scene& scene, double d50,
                                 const std::string& bed_file, const std::string& scene_file);

// A material for the walls, appended to w's table: every pair with it is `like`'s pair with that material
// (the layer's springs and dashpots), with Coulomb coefficient mu. Returns its id.
int add_wall_material(World& w, int like, double mu);
// The four walls around w's dynamic bodies, each capsule (radius) just touching the outermost element.
BiaxialWalls enclose_sample(World& w, int wall_material, double radius);

// The sample as JSON for the stage's meta (window, layer bounds, d50, density, walls).
nlohmann::json to_json(const BiaxialSample& s);
BiaxialWalls biaxial_walls_from_json(const nlohmann::json& j, const std::string& file);

}  // namespace pilebed
