// PointCloudSubsampler: voxel subsampling of a PLY point cloud, at most one point per cube.
//
// The cubes have side --resolution and are aligned on the cloud's minimum corner (the voxel
// of a point: floor((p - min) / resolution) per axis, in double). Per occupied cube:
//
// - --mode centroid (the default, what the original's program writes): the mean of its
//   points; its normals (nx, ny, nz, when the cloud has them) the sum of theirs
//   re-normalised; every other property (colours, intensity...) that of the point nearest
//   the mean. The points are written in the order of the cubes (z slowest, x fastest), as
//   `rdc.lidar.filtering.voxel_subsample(..., VoxelMode.CENTROID)` writes them;
// - --mode nearest: the point nearest the mean, unchanged (every property as it was), the
//   points kept in their input order, as rdc's step 1 subsamples (`voxel_subsample`'s
//   default, `VoxelMode.NEAREST`): measured points stay measured points.
//
// A tie for the nearest point goes to the first in the input. Positions are read as stored
// (float32 or float64) and written back in their own type.
#include <algorithm>
#include <cstdio>
#include <string>
#include <vector>

#include <pcl/common/io.h>

#include "common.hpp"

namespace {

int subsample(const pcl_util::Arguments& args) {
  const std::string input = args.text("point_cloud_path");
  const std::string output = args.text("output");
  const double resolution = args.positive("resolution");
  const std::string mode = args.text("mode");
  if (mode != "centroid" && mode != "nearest") {
    throw pcl_util::UsageError("--mode " + mode + ": centroid or nearest");
  }
  const bool centroid = mode == "centroid";

  const pcl::PCLPointCloud2 cloud = pcl_util::load_ply(input, "input cloud");
  const std::vector<Eigen::Vector3d> points = pcl_util::positions_of(cloud);
  const std::vector<std::string> normal_names = pcl_util::normal_fields(cloud);
  std::vector<Eigen::Vector3f> normals;
  if (centroid && !normal_names.empty()) normals = pcl_util::normals_of(cloud, input);
  std::vector<std::size_t> voxel_of;
  const pcl_util::Voxels voxels = pcl_util::voxel_subsample(
      points, resolution, normals.empty() ? nullptr : &normals, &voxel_of);
  std::vector<std::size_t> nearest = pcl_util::nearest_to_centroids(points, voxels, voxel_of);
  if (!centroid) std::sort(nearest.begin(), nearest.end());
  const pcl::Indices indices(nearest.begin(), nearest.end());

  pcl::PCLPointCloud2 out;
  pcl::copyPointCloud(cloud, indices, out);
  if (centroid) {
    const std::size_t m = voxels.centroids.size();
    const char* axes[3] = {"x", "y", "z"};
    std::vector<double> values(m);
    for (int a = 0; a < 3; ++a) {
      for (std::size_t v = 0; v < m; ++v) values[v] = voxels.centroids[v][a];
      pcl_util::set_column(out, axes[a], values);
    }
    for (std::size_t a = 0; a < normal_names.size(); ++a) {
      for (std::size_t v = 0; v < m; ++v) values[v] = voxels.normals[v][a];
      pcl_util::set_column(out, normal_names[a], values);
    }
  }
  pcl_util::write_cloud(output, out);
  std::printf("PointCloudSubsampler: %zu of %zu points (%s of each %g m cube): %s\n",
              indices.size(), points.size(),
              centroid ? "the mean" : "the point nearest the mean", resolution, output.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  pcl_util::Arguments args(
      "PointCloudSubsampler",
      "Voxel subsampling of a PLY point cloud: one point per occupied cube of side RESOLUTION\n"
      "(cubes aligned on the cloud's minimum corner), the mean of its points (--mode\n"
      "centroid, normals averaged, other properties of the point nearest the mean) or the\n"
      "point nearest that mean, unchanged (--mode nearest, as rdc's step 1).");
  args.required("point_cloud_path", "PLY", "the cloud to subsample");
  args.required("output", "PLY", "where to write the subsampled cloud, a binary PLY");
  args.optional("resolution", "M", "side of the cubes, metres", "0.2");
  args.optional("mode", "centroid|nearest",
                "each cube's mean, or its point nearest the mean (kept as it was)", "centroid");
  return pcl_util::run_main(args, argc, argv, subsample);
}
