#pragma once
// Decodes a PNG file with libpng (independent of the cairo writer under
// test) for the figure tests: tests/experiments/figures_test.cpp and
// study_figures_test.cpp. Link PNG::PNG.
#include <png.h>

#include <cstring>
#include <string>
#include <vector>

namespace diffeoflow::testing {

struct DecodedPng {
  bool ok = false;
  int width = 0, height = 0;
  std::vector<unsigned char> rgba;  // row-major, 4 bytes per pixel
  std::string message;
};

inline DecodedPng DecodePng(const std::string& path) {
  DecodedPng result;
  png_image image;
  std::memset(&image, 0, sizeof(image));
  image.version = PNG_IMAGE_VERSION;
  if (!png_image_begin_read_from_file(&image, path.c_str())) {
    result.message = image.message;
    return result;
  }
  image.format = PNG_FORMAT_RGBA;
  result.rgba.resize(PNG_IMAGE_SIZE(image));
  if (!png_image_finish_read(&image, nullptr, result.rgba.data(), 0, nullptr)) {
    result.message = image.message;
    png_image_free(&image);
    return result;
  }
  result.ok = true;
  result.width = static_cast<int>(image.width);
  result.height = static_cast<int>(image.height);
  return result;
}

// Pixels whose colour satisfies pred(r, g, b).
template <typename Pred>
int CountPixels(const DecodedPng& png, Pred pred) {
  int count = 0;
  for (size_t k = 0; k + 3 < png.rgba.size(); k += 4) {
    if (pred(png.rgba[k], png.rgba[k + 1], png.rgba[k + 2])) ++count;
  }
  return count;
}

inline int NonWhitePixels(const DecodedPng& png) {
  return CountPixels(png, [](int r, int g, int b) { return r < 250 || g < 250 || b < 250; });
}

}  // namespace diffeoflow::testing
