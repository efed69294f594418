#include "phenopod/simulate/mesh.h"

#include <Eigen/Geometry>

namespace phenopod::sim {

int Mesh::AddVertex(const Eigen::Vector3f& position, const Eigen::Vector3f& normal,
                    const Eigen::Vector2f& uv) {
  positions.push_back(position);
  normals.push_back(normal);
  uvs.push_back(uv);
  return static_cast<int>(positions.size()) - 1;
}

void Mesh::AddTriangle(int a, int b, int c, Label label, int32_t phytomer, Material material) {
  triangles.emplace_back(a, b, c);
  triangle_label.push_back(label);
  triangle_phytomer.push_back(phytomer);
  triangle_material.push_back(material);
}

void Mesh::Append(const Mesh& other) {
  const int offset = static_cast<int>(positions.size());
  positions.insert(positions.end(), other.positions.begin(), other.positions.end());
  normals.insert(normals.end(), other.normals.begin(), other.normals.end());
  uvs.insert(uvs.end(), other.uvs.begin(), other.uvs.end());
  triangles.reserve(triangles.size() + other.triangles.size());
  for (const Eigen::Vector3i& t : other.triangles) triangles.push_back(t.array() + offset);
  triangle_label.insert(triangle_label.end(), other.triangle_label.begin(),
                        other.triangle_label.end());
  triangle_phytomer.insert(triangle_phytomer.end(), other.triangle_phytomer.begin(),
                           other.triangle_phytomer.end());
  triangle_material.insert(triangle_material.end(), other.triangle_material.begin(),
                           other.triangle_material.end());
}

// Winding convention: call u the direction of increasing column and v that of increasing row.
// Each cell (r, c) becomes the triangles (r,c) (r,c+1) (r+1,c+1) and (r,c) (r+1,c+1) (r+1,c),
// which are counter-clockwise seen from the side u x v points to. So a surface whose columns
// run counter-clockwise around an upward axis (seen from above) and whose rows run upwards gets
// outward normals, and a sheet with columns along +x and rows along +y faces +z. The renderer
// shades both sides, so a wrong winding only matters to consumers that rely on it.
void Mesh::AddGrid(int first_vertex, int rows, int cols, Label label, int32_t phytomer,
                   Material material, bool wrap_cols) {
  if (rows < 2 || cols < 2) return;
  const int cells_per_row = wrap_cols ? cols : cols - 1;
  triangles.reserve(triangles.size() + 2 * static_cast<size_t>(rows - 1) * cells_per_row);
  for (int r = 0; r + 1 < rows; ++r) {
    for (int c = 0; c < cells_per_row; ++c) {
      const int c1 = (c + 1) % cols;
      const int v00 = first_vertex + r * cols + c;
      const int v01 = first_vertex + r * cols + c1;
      const int v10 = first_vertex + (r + 1) * cols + c;
      const int v11 = first_vertex + (r + 1) * cols + c1;
      AddTriangle(v00, v01, v11, label, phytomer, material);
      AddTriangle(v00, v11, v10, label, phytomer, material);
    }
  }
}

double Mesh::Area() const {
  double area = 0;
  for (const Eigen::Vector3i& t : triangles) {
    const Eigen::Vector3d a = positions[t[0]].cast<double>();
    const Eigen::Vector3d b = positions[t[1]].cast<double>();
    const Eigen::Vector3d c = positions[t[2]].cast<double>();
    area += 0.5 * (b - a).cross(c - a).norm();
  }
  return area;
}

}  // namespace phenopod::sim
