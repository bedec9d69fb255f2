#include "tagvio/frontend/tag_family.hpp"

#include <cstdlib>
#include <cstring>

extern "C" {
#include <apriltag/apriltag.h>
#include <apriltag/tag16h5.h>
#include <apriltag/tag25h9.h>
#include <apriltag/tag36h11.h>
}

#include <opencv2/imgproc.hpp>

#include "tagvio/core/errors.hpp"

namespace tagvio {
std::vector<std::string> TagFamily::knownNames() { return {"tag36h11", "tag25h9", "tag16h5", "aprilgrid"}; }

TagFamily::TagFamily(const std::string& name) {
  if (name == "tag36h11") {
    fam_ = tag36h11_create();
    destroy_ = tag36h11_destroy;
  } else if (name == "tag25h9") {
    fam_ = tag25h9_create();
    destroy_ = tag25h9_destroy;
  } else if (name == "tag16h5") {
    fam_ = tag16h5_create();
    destroy_ = tag16h5_destroy;
  } else if (name == "aprilgrid" || name == "aprilgrid36h11") {
    // tag36h11 with a two-cell border: its bit positions moved in by one cell. tag36h11_create allocates the bit
    // tables per family (tag36h11_destroy frees them), so they are shifted in place
    fam_ = tag36h11_create();
    destroy_ = tag36h11_destroy;
    for (uint32_t i = 0; i < fam_->nbits; ++i) {
      fam_->bit_x[i] += 1;
      fam_->bit_y[i] += 1;
    }
    fam_->width_at_border = 10;
    fam_->total_width = 12;
  } else {
    std::string known;
    for (const auto& n : knownNames()) known += (known.empty() ? "" : ", ") + n;
    throw ConfigError("unknown tag family '" + name + "' (known: " + known + ")");
  }
  name_ = (name == "aprilgrid36h11") ? "aprilgrid" : name;
}

TagFamily::~TagFamily() {
  if (fam_ && destroy_) destroy_(fam_);
}

TagFamily::TagFamily(TagFamily&& o) noexcept
    : name_(std::move(o.name_)), fam_(o.fam_), destroy_(o.destroy_) {
  o.fam_ = nullptr;
  o.destroy_ = nullptr;
}

TagFamily& TagFamily::operator=(TagFamily&& o) noexcept {
  if (this != &o) {
    if (fam_ && destroy_) destroy_(fam_);
    name_ = std::move(o.name_);
    fam_ = o.fam_;
    destroy_ = o.destroy_;
    o.fam_ = nullptr;
    o.destroy_ = nullptr;
  }
  return *this;
}

int TagFamily::numIds() const { return static_cast<int>(fam_->ncodes); }
int TagFamily::widthAtBorder() const { return fam_->width_at_border; }
int TagFamily::totalWidth() const { return fam_->total_width; }

cv::Mat TagFamily::render(int id, int pixels_per_cell) const {
  if (id < 0 || id >= numIds())
    throw ConfigError("tag id " + std::to_string(id) + " is outside family " + name_ + " (0.." +
                      std::to_string(numIds() - 1) + ")");
  if (pixels_per_cell < 1) throw ConfigError("pixels_per_cell must be >= 1");
  // cell image as AprilTag's own apriltag_to_image lays it out: black everywhere, a white ring outside
  // the black border, then a white cell for every set bit of the code.
  const int W = fam_->total_width;
  cv::Mat cells(W, W, CV_8UC1, cv::Scalar(0));
  const bool rev = fam_->reversed_border;
  const int white_w = fam_->width_at_border + (rev ? 0 : 2);
  const int white_s = (W - white_w) / 2;
  const int black_w = fam_->width_at_border + (rev ? 2 : 0);
  const int black_s = (W - black_w) / 2;
  // everything outside the black square is the quiet zone: white
  for (int y = 0; y < W; ++y)
    for (int x = 0; x < W; ++x) {
      bool inside_black = x >= black_s && x < black_s + black_w && y >= black_s && y < black_s + black_w;
      if (!inside_black) cells.at<uint8_t>(y, x) = 255;
    }
  if (rev) {
    // reversed-border families: the ring just inside the white border is white
    for (int i = 0; i < white_w; ++i) {
      cells.at<uint8_t>(white_s, white_s + i) = 255;
      cells.at<uint8_t>(white_s + white_w - 1, white_s + i) = 255;
      cells.at<uint8_t>(white_s + i, white_s) = 255;
      cells.at<uint8_t>(white_s + i, white_s + white_w - 1) = 255;
    }
  }
  const int border_start = (W - fam_->width_at_border) / 2;
  const uint64_t code = fam_->codes[id];
  for (uint32_t i = 0; i < fam_->nbits; ++i) {
    if (code & (uint64_t(1) << (fam_->nbits - i - 1)))
      cells.at<uint8_t>(int(fam_->bit_y[i]) + border_start, int(fam_->bit_x[i]) + border_start) = 255;
  }
  cv::Mat out;
  cv::resize(cells, out, cv::Size(W * pixels_per_cell, W * pixels_per_cell), 0, 0, cv::INTER_NEAREST);
  return out;
}

}  // namespace tagvio
