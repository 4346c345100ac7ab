#pragma once
// Image files and encoded images: reading and decoding RGB and depth, writing PNGs, and a frame's
// image with the bytes it came in (for a client that sends it on as it is).
// Thread-safety: free functions, reentrant.

#include <filesystem>
#include <string>
#include <string_view>

#include "core/status.h"
#include "core/types.h"

namespace spheremap {

// Image loading. RGB (3 channels, R G B; grey images in all three) from any format OpenCV reads;
// 8-bit RGB and grey PNGs (and LoadDepth's 16-bit grey ones) through a faster reader over
// libdeflate (png_reader.h). A corrupt
// or truncated PNG is a DataLoss error naming the file.
Result<ImageU8> LoadRgb(const std::filesystem::path& path);
// One frame's image as LoadRgb decodes it, with the file's bytes as read (PNG/JPEG): for a
// client that sends the frame on (a relocalisation request) without reading or encoding it again.
struct FrameImage {
  ImageU8 rgb;
  std::string encoded;
  ImageF depth;  // metres, the image's size; empty without one (LoadFrameImage reads the image alone)
};
Result<FrameImage> LoadFrameImage(const std::filesystem::path& path);
// A frame's image as a query takes it, owning nothing: the pixels and, when the caller has them,
// the bytes they were decoded from (empty otherwise: a client that sends the frame encodes it),
// and the frame's depth when its camera has one (an RGB-D camera; metres, the image's size).
struct FrameView {
  FrameView(const ImageU8& pixels) : rgb(pixels) {}  // NOLINT: implicit, pixels alone
  FrameView(const ImageU8& pixels, const ImageF* depth_m) : rgb(pixels), depth(depth_m) {}
  FrameView(const FrameImage& f)  // NOLINT: implicit
      : rgb(f.rgb), encoded(f.encoded), depth(f.depth.empty() ? nullptr : &f.depth) {}
  const ImageU8& rgb;
  std::string_view encoded;
  const ImageF* depth = nullptr;  // not owned; nullptr: none
};
// The same from encoded bytes (PNG, JPEG, ...: a network request); InvalidArgument for bytes that
// do not decode or an image over `max_side` pixels on a side.
Result<ImageU8> DecodeRgb(std::string_view bytes, int max_side = 4096);
// Depth in metres: PNG16 / depth_scale, or EXR float as is; unknown -> 0.
Result<ImageF> LoadDepth(const std::filesystem::path& path, double depth_scale);
Status SaveRgbPng(const std::filesystem::path& path, const ImageU8& rgb);
// The same PNG file's bytes in memory (8-bit RGB or grey, as the image's channels).
Result<std::string> EncodeRgbPng(const ImageU8& rgb);
// Writes depth as 16-bit PNG at depth_scale; values beyond 65535 / depth_scale become 0 (unknown).
Status SaveDepthPng(const std::filesystem::path& path, const ImageF& depth, double depth_scale);

}  // namespace spheremap
