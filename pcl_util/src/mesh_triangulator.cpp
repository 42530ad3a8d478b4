// MeshTriangulator: a triangle mesh of a lidar cloud with normals, by PCL's greedy projection
// triangulation (pcl::GreedyProjectionTriangulation), as the original's earlier pipelines made
// the occlusion mesh.
//
// The cloud (--point_normal_cloud_path: x, y, z and nx, ny, nz, e.g.
// Workspace/Lidar/lidar_with_normals.ply) is first subsampled at --resolution exactly as rdc's
// step 9 subsamples it for fused.ply (`rdc.lidar.filtering.voxel_means`): one point per
// occupied cube (cubes aligned on the cloud's minimum corner), the mean of its points and of
// their normals (re-normalised), z slowest. Those points, each joined to neighbours within
// --search_radius (default twice the resolution, the original's), are triangulated: a
// neighbour farther than --mu times the point's nearest-neighbour distance is left out, at
// most --max_neighbours are looked at, and two points whose normals differ by more than
// --max_surface_angle degrees are not joined; the triangles' angles stay within --min_angle
// and --max_angle degrees. The defaults are the original's (mu 2.5, 100 neighbours, 90
// degrees, angles 0 to 360: no limit).
//
// The mesh (--out_mesh) is written as rdc writes its meshes (`rdc.formats.mesh.write_mesh`):
// binary little-endian float32 x, y, z per vertex, then the faces (uchar 3, int32 indices).
// Its vertices are the subsampled points, all of them and in their order (a point no
// triangle uses stays, as in PCL's mesh), so vertex i is point i of step 9's fused.ply.
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include <pcl/search/kdtree.h>
#include <pcl/surface/gp3.h>

#include "common.hpp"

namespace {

constexpr double kDegree = M_PI / 180.0;

using Face = std::array<std::int32_t, 3>;

template <typename T>
void put(std::vector<char>& buffer, T value) {  // little-endian hosts only (x86, arm64)
  const char* bytes = reinterpret_cast<const char*>(&value);
  buffer.insert(buffer.end(), bytes, bytes + sizeof(T));
}

void write_mesh(const std::string& path, const std::vector<Eigen::Vector3d>& vertices,
                const std::vector<Face>& faces) {
  pcl_util::AtomicFile file(path);
  std::ofstream stream(file.temporary(), std::ios::binary | std::ios::trunc);
  if (!stream) throw pcl_util::Failure("cannot write " + path);
  stream << "ply\nformat binary_little_endian 1.0\nelement vertex " << vertices.size()
         << "\nproperty float x\nproperty float y\nproperty float z\nelement face "
         << faces.size() << "\nproperty list uchar int vertex_indices\nend_header\n";
  std::vector<char> buffer;
  buffer.reserve(vertices.size() * 12 + faces.size() * 13);
  for (const auto& v : vertices) {
    for (int a = 0; a < 3; ++a) put(buffer, static_cast<float>(v[a]));
  }
  for (const auto& face : faces) {
    put(buffer, static_cast<std::uint8_t>(3));
    for (std::int32_t index : face) put(buffer, index);
  }
  stream.write(buffer.data(), static_cast<std::streamsize>(buffer.size()));
  stream.close();
  if (!stream) throw pcl_util::Failure("writing " + path + " failed (disk full?)");
  file.commit();
}

int triangulate(const pcl_util::Arguments& args) {
  const std::string input = args.text("point_normal_cloud_path");
  const std::string output = args.text("out_mesh");
  const double resolution = args.positive("resolution");
  const double radius = args.text("search_radius").empty() ? 2.0 * resolution
                                                           : args.positive("search_radius");
  const double mu = args.positive("mu");
  const long neighbours = args.count("max_neighbours", 3);
  const double surface_angle = args.positive("max_surface_angle");
  const double min_angle = args.number("min_angle");
  const double max_angle = args.positive("max_angle");
  if (min_angle < 0 || min_angle >= 60) {
    throw pcl_util::UsageError("--min_angle " + args.text("min_angle") +
                               ": must be at least 0 and below 60 degrees");
  }
  if (max_angle <= 60) {
    throw pcl_util::UsageError("--max_angle " + args.text("max_angle") +
                               ": must be above 60 degrees");
  }

  const pcl::PCLPointCloud2 blob = pcl_util::load_ply(input, "input cloud");
  const std::vector<Eigen::Vector3d> points = pcl_util::positions_of(blob);
  const std::vector<Eigen::Vector3f> normals = pcl_util::normals_of(blob, input);
  const pcl_util::Voxels voxels = pcl_util::voxel_subsample(points, resolution, &normals);

  // the subsampled points with a normal (a voxel whose normals cancel out has none)
  pcl::PointCloud<pcl::PointNormal>::Ptr cloud(new pcl::PointCloud<pcl::PointNormal>);
  std::vector<std::int32_t> voxel_of_point;
  for (std::size_t v = 0; v < voxels.centroids.size(); ++v) {
    if (voxels.normals[v].squaredNorm() == 0) continue;
    pcl::PointNormal p;
    p.getVector3fMap() = voxels.centroids[v].cast<float>();
    p.getNormalVector3fMap() = voxels.normals[v];
    p.curvature = 0;
    cloud->push_back(p);
    voxel_of_point.push_back(static_cast<std::int32_t>(v));
  }
  if (cloud->size() < 3) {
    throw pcl_util::Failure(input + ": " + std::to_string(cloud->size()) +
                            " points with a normal at " + args.text("resolution") +
                            " m: too few to triangulate (give a finer --resolution)");
  }

  pcl::search::KdTree<pcl::PointNormal>::Ptr tree(new pcl::search::KdTree<pcl::PointNormal>);
  tree->setInputCloud(cloud);
  pcl::GreedyProjectionTriangulation<pcl::PointNormal> gp3;
  gp3.setSearchRadius(radius);
  gp3.setMu(mu);
  gp3.setMaximumNearestNeighbors(static_cast<int>(neighbours));
  gp3.setMaximumSurfaceAngle(surface_angle * kDegree);
  gp3.setMinimumAngle(min_angle * kDegree);
  gp3.setMaximumAngle(max_angle * kDegree);
  gp3.setNormalConsistency(args.flag("normal_consistency"));
  gp3.setConsistentVertexOrdering(true);
  gp3.setInputCloud(cloud);
  gp3.setSearchMethod(tree);
  std::vector<pcl::Vertices> polygons;
  gp3.reconstruct(polygons);

  std::vector<Face> faces;
  faces.reserve(polygons.size());
  for (const auto& polygon : polygons) {
    if (polygon.vertices.size() != 3) continue;  // GP3 makes triangles only
    faces.push_back({voxel_of_point[polygon.vertices[0]], voxel_of_point[polygon.vertices[1]],
                     voxel_of_point[polygon.vertices[2]]});
  }
  write_mesh(output, voxels.centroids, faces);
  std::printf(
      "MeshTriangulator: %zu triangles on %zu points (%zu lidar points at %g m, edges up to "
      "%g m): %s\n",
      faces.size(), voxels.centroids.size(), points.size(), resolution, radius, output.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  pcl_util::Arguments args(
      "MeshTriangulator",
      "Triangulates a lidar cloud with normals, subsampled at RESOLUTION as rdc's step 9\n"
      "subsamples it, by PCL's greedy projection triangulation (the original's earlier\n"
      "occlusion mesh), and writes the mesh as rdc writes its meshes.");
  args.required("point_normal_cloud_path", "PLY", "the cloud, with normals (nx, ny, nz)");
  args.required("out_mesh", "PLY", "where to write the mesh");
  args.optional("resolution", "M", "voxel side of the subsampling, metres", "0.2");
  args.optional("search_radius", "M", "longest edge, metres (default: 2 x --resolution)", "");
  args.optional("mu", "MU", "neighbours kept within MU x the nearest neighbour's distance", "2.5");
  args.optional("max_neighbours", "N", "most neighbours looked at per point", "100");
  args.optional("max_surface_angle", "DEG", "most angle between the normals of joined points",
                "90");
  args.optional("min_angle", "DEG", "smallest angle of a triangle", "0");
  args.optional("max_angle", "DEG", "largest angle of a triangle (360: no limit)", "360");
  args.optional("normal_consistency", "0|1", "1: the normals are consistently oriented", "1");
  return pcl_util::run_main(args, argc, argv, triangulate);
}
