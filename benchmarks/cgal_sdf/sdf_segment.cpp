// CGAL's SDF segmentation of one mesh, for benchmarks/cgal_speed.py.
// Usage: sdf_segment IN.off K OUT.seg   (one label per face, the file's face order)
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/mesh_segmentation.h>
#include <CGAL/Polygon_mesh_processing/IO/polygon_mesh_io.h>

#include <cstdlib>
#include <fstream>
#include <iostream>

typedef CGAL::Exact_predicates_inexact_constructions_kernel Kernel;
typedef CGAL::Surface_mesh<Kernel::Point_3> Mesh;
typedef Mesh::Face_index Face;

int main(int argc, char** argv) {
  if (argc != 4) {
    std::cerr << "usage: sdf_segment IN.off K OUT.seg\n";
    return 2;
  }
  Mesh mesh;
  if (!CGAL::IO::read_polygon_mesh(argv[1], mesh) || mesh.is_empty()) {
    std::cerr << "cannot read " << argv[1] << "\n";
    return 3;
  }
  const std::size_t k = std::strtoul(argv[2], nullptr, 10);
  auto sdf = mesh.add_property_map<Face, double>("f:sdf").first;
  CGAL::sdf_values(mesh, sdf);
  auto segment = mesh.add_property_map<Face, std::size_t>("f:sid").first;
  CGAL::segmentation_from_sdf_values(mesh, sdf, segment, k);
  std::ofstream out(argv[3]);
  for (Face f : mesh.faces()) out << segment[f] << "\n";
  return 0;
}
