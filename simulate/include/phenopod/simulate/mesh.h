#pragma once
// Triangle meshes of simulated scenes: geometry plus what the renderer and the ground truth need
// per triangle (label, phytomer, material).

#include <cstdint>
#include <vector>

#include <Eigen/Core>

#include "phenopod/core/labels.h"

namespace phenopod::sim {

// Surface kinds; each has its own procedural texture and reflectance (appearance.h).
enum class Material : uint8_t {
  kLeaf,
  kStem,      // stem and sheath
  kSoil,
  kPot,
  kBench,
  kBackdrop,
  kTurntable,
};

struct Mesh {
  std::vector<Eigen::Vector3f> positions;  // world frame, metres
  std::vector<Eigen::Vector3f> normals;    // unit, per vertex
  std::vector<Eigen::Vector2f> uvs;        // texture coordinates in metres along the surface
  std::vector<Eigen::Vector3i> triangles;  // counter-clockwise seen from the normal side
  std::vector<Label> triangle_label;
  std::vector<int32_t> triangle_phytomer;  // 0 = none
  std::vector<Material> triangle_material;

  size_t vertex_count() const { return positions.size(); }
  size_t triangle_count() const { return triangles.size(); }

  // Adds a vertex and returns its index.
  int AddVertex(const Eigen::Vector3f& position, const Eigen::Vector3f& normal,
                const Eigen::Vector2f& uv);
  void AddTriangle(int a, int b, int c, Label label, int32_t phytomer, Material material);
  // Appends another mesh (indices shifted).
  void Append(const Mesh& other);
  // Adds a grid of rows x cols vertices (row-major, already added from `first_vertex`) as
  // triangles: the standard way every surface in the plant model is tessellated. Triangles are
  // counter-clockwise seen from the side that (column direction) x (row direction) points to;
  // wrap_cols joins the last column to the first (tubes: columns counter-clockwise around an
  // upward axis, rows upwards, give outward normals).
  void AddGrid(int first_vertex, int rows, int cols, Label label, int32_t phytomer,
               Material material, bool wrap_cols = false);

  // Sum of triangle areas, optionally only those with a given phytomer and label.
  double Area() const;
};

}  // namespace phenopod::sim
