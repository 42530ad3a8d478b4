// NormalsTransfer: orients a lidar cloud's normals like those of the reconstruction.
//
// The reconstruction's cloud with normals (--georef_dense, e.g. Thorough/georef_dense.ply,
// whose normals face the cameras that saw each point) is cleaned of its stray points by a
// statistical outlier removal (--knn, --std: the original's 6 and 0.1; --knn 0 keeps every
// point) and moved by --georef_matrix (a 4x4 or 3x4 matrix taking it into the lidar's frame,
// normals by the inverse transpose; default the identity). Each lidar normal (--lidar, its
// nx, ny, nz) whose dot product with the normal of its nearest cleaned reconstructed point
// (pcl::KdTreeFLANN) is negative is flipped. The lidar is written to --output_cloud with
// every vertex property as it was, in its order, only the flipped normals changed.
//
// rdc's own step 9 orients the lidar normals from the same reconstructed points another way:
// towards the mean centre of the cameras that see the nearest one
// (`rdc.gt.occluders.lidar_viewpoints`, `rdc.lidar.normals.orient_normals`).
#include <cstdio>
#include <iostream>
#include <string>
#include <vector>

#include <Eigen/Dense>
#include <pcl/filters/statistical_outlier_removal.h>
#include <pcl/kdtree/kdtree_flann.h>

#include "common.hpp"

namespace {

int transfer(const pcl_util::Arguments& args) {
  const std::string georef_path = args.text("georef_dense");
  const std::string lidar_path = args.text("lidar");
  const std::string output = args.text("output_cloud");
  long knn = args.count("knn", 0);
  const double std_ratio = args.positive("std");
  Eigen::Matrix4d matrix = Eigen::Matrix4d::Identity();
  if (!args.text("georef_matrix").empty()) {
    matrix = pcl_util::read_matrix(args.text("georef_matrix"));
  }
  const Eigen::Matrix3d linear = matrix.topLeftCorner<3, 3>();
  if (!(std::abs(linear.determinant()) > 1e-12)) {
    throw pcl_util::Failure(args.text("georef_matrix") + ": the matrix is not invertible");
  }
  const Eigen::Matrix3d normal_matrix = linear.inverse().transpose();

  const pcl::PCLPointCloud2 georef_blob = pcl_util::load_ply(georef_path, "reconstruction cloud");
  const auto georef = pcl_util::xyz_of(georef_blob);
  const std::vector<Eigen::Vector3f> georef_normals =
      pcl_util::normals_of(georef_blob, georef_path);
  pcl::PCLPointCloud2 lidar = pcl_util::load_ply(lidar_path, "lidar cloud");
  const auto lidar_xyz = pcl_util::xyz_of(lidar);
  const std::vector<Eigen::Vector3f> lidar_normals = pcl_util::normals_of(lidar, lidar_path);

  pcl::Indices kept;
  const std::size_t n = georef->size();
  if (knn == 0 || n < 2) {
    kept.resize(n);
    for (std::size_t i = 0; i < n; ++i) kept[i] = static_cast<pcl::index_t>(i);
  } else {
    if (static_cast<std::size_t>(knn) > n - 1) {
      std::cerr << "NormalsTransfer: --knn " << knn << " but the reconstruction has " << n
                << " points: using " << n - 1 << " neighbours\n";
      knn = static_cast<long>(n - 1);
    }
    pcl::StatisticalOutlierRemoval<pcl::PointXYZ> filter;
    filter.setInputCloud(georef);
    filter.setMeanK(static_cast<int>(knn));
    filter.setStddevMulThresh(std_ratio);
    filter.filter(kept);
  }
  if (kept.empty()) {
    throw pcl_util::Failure(georef_path + ": no point left after the outlier removal (give a "
                                          "larger --std, or --knn 0)");
  }
  pcl::PointCloud<pcl::PointXYZ>::Ptr moved(new pcl::PointCloud<pcl::PointXYZ>);
  moved->resize(kept.size());
  std::vector<Eigen::Vector3d> moved_normals(kept.size());
  for (std::size_t j = 0; j < kept.size(); ++j) {
    const Eigen::Vector3d p = (*georef)[kept[j]].getVector3fMap().cast<double>();
    (*moved)[j].getVector3fMap() = (linear * p + matrix.topRightCorner<3, 1>()).cast<float>();
    moved_normals[j] = normal_matrix * georef_normals[kept[j]].cast<double>();
  }

  pcl::KdTreeFLANN<pcl::PointXYZ> tree;
  tree.setInputCloud(moved);
  const std::size_t m = lidar_xyz->size();
  std::vector<char> flip(m, 0);
#pragma omp parallel for schedule(static)
  for (long i = 0; i < static_cast<long>(m); ++i) {
    pcl::Indices index(1);
    std::vector<float> squared(1);
    if (tree.nearestKSearch((*lidar_xyz)[i], 1, index, squared) != 1) continue;
    flip[i] = lidar_normals[i].cast<double>().dot(moved_normals[index[0]]) < 0 ? 1 : 0;
  }
  std::size_t flipped = 0;
  const std::vector<std::string> names = pcl_util::normal_fields(lidar);
  for (const std::string& name : names) {  // as stored, only the flipped ones negated
    std::vector<double> values = pcl_util::values_of(lidar, name);
    for (std::size_t i = 0; i < m; ++i) {
      if (flip[i]) values[i] = -values[i];
    }
    pcl_util::set_column(lidar, name, values);
  }
  for (char f : flip) flipped += f ? 1 : 0;
  pcl_util::write_cloud(output, lidar);
  std::printf(
      "NormalsTransfer: %zu of %zu lidar normals flipped to agree with their nearest of %zu "
      "reconstructed points (%zu before the outlier removal): %s\n",
      flipped, m, kept.size(), n, output.c_str());
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  pcl_util::Arguments args(
      "NormalsTransfer",
      "Flips each lidar normal that points away from the normal of its nearest reconstructed\n"
      "point (the reconstruction cleaned by a statistical outlier removal and moved by\n"
      "GEOREF_MATRIX), and writes the lidar with every property, only those normals changed.");
  args.required("georef_dense", "PLY", "the reconstruction's cloud, with normals");
  args.required("lidar", "PLY", "the lidar, with normals");
  args.required("output_cloud", "PLY", "where to write the lidar with its normals oriented");
  args.optional("georef_matrix", "TXT",
                "4x4 matrix taking the reconstruction into the lidar's frame (default: the "
                "identity)",
                "");
  args.optional("knn", "K", "neighbours of the reconstruction's outlier removal (0: none)", "6");
  args.optional("std", "STD", "its largest mean distance kept, in standard deviations", "0.1");
  return pcl_util::run_main(args, argc, argv, transfer);
}
