spheremap_add_library(NAME mapstore
  SRCS src/types.cc src/blob.cc src/codec_zstd.cc src/codec_depth.cc src/depth_near_lossless.cc src/residual_coder.cc src/codec_image.cc
       src/codec_saliency.cc src/codec_salient_sectors.cc src/sqlite_util.cc src/map_store.cc
       src/sqlite_rows.cc src/sqlite_schema.cc src/sqlite_connections.cc src/sqlite_writes.cc src/sqlite_queries.cc
       src/sqlite_iterator.cc src/sqlite_stats.cc src/sqlite_artifacts.cc src/sqlite_maintenance.cc
       src/pg_util.cc src/pg_store.cc src/pg_writes.cc src/pg_queries.cc src/pg_index.cc src/map_copy.cc src/pg_maps.cc
       src/cloud.cc src/codec_draco.cc src/position_index.cc src/map_diff.cc src/blob_check.cc src/store_common.cc src/geodesy.cc src/geojson.cc
  PUBLIC_LINK spheremap::core absl::status absl::statusor absl::synchronization Eigen3::Eigen
  PRIVATE_LINK PkgConfig::proj nlohmann_json::nlohmann_json SQLite::SQLite3 PkgConfig::libpq spheremap::zstd spheremap::opencv ZLIB::ZLIB spheremap::draco Threads::Threads)

spheremap_add_test(NAME mapstore/types_test SRCS src/types_test.cc LINK spheremap::mapstore)
spheremap_add_test(NAME mapstore/codec_test SRCS src/codec_test.cc LINK spheremap::mapstore)
spheremap_add_test(NAME mapstore/depth_near_lossless_test SRCS src/depth_near_lossless_test.cc LINK spheremap::mapstore)
spheremap_add_test(NAME mapstore/range_coder_test SRCS src/range_coder_test.cc LINK spheremap::mapstore)
spheremap_add_test(NAME mapstore/map_store_test SRCS src/map_store_test.cc LINK spheremap::mapstore spheremap::pg_cluster)
spheremap_add_test(NAME mapstore/cloud_test SRCS src/cloud_test.cc LINK spheremap::mapstore)
spheremap_add_test(NAME mapstore/geodesy_test SRCS src/geodesy_test.cc LINK spheremap::mapstore nlohmann_json::nlohmann_json)
spheremap_add_test(NAME mapstore/map_diff_test SRCS src/map_diff_test.cc LINK spheremap::mapstore)
spheremap_add_test(NAME mapstore/pg_store_test SRCS src/pg_store_test.cc LINK spheremap::mapstore spheremap::pg_cluster PkgConfig::libpq)
