#include "experiments/figures.hpp"

#include <cairo-svg.h>
#include <cairo.h>

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <functional>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "experiments/atomic_file.hpp"
#include "integrators/errors.hpp"
#include "problems/learned_system.hpp"

namespace diffeoflow {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr const char* kFontFace = "DejaVu Sans";

struct Colour {
  double r, g, b;
};

Colour Hex(unsigned rgb) {
  return {((rgb >> 16) & 0xff) / 255.0, ((rgb >> 8) & 0xff) / 255.0, (rgb & 0xff) / 255.0};
}

// Tableau 10: distinguishable on white, and in grey scale by lightness.
const std::array<unsigned, 10> kMethodPalette = {0x1f77b4, 0xff7f0e, 0x2ca02c, 0xd62728, 0x9467bd,
                                                 0x8c564b, 0xe377c2, 0x7f7f7f, 0xbcbd22, 0x17becf};

Colour MethodColour(size_t m) { return Hex(kMethodPalette[m % kMethodPalette.size()]); }

// Viridis at five anchors, linearly interpolated: perceptually ordered, so
// the contour levels read from low (dark) to high (light).
Colour Viridis(double t) {
  static const std::array<Colour, 5> anchors = {Hex(0x440154), Hex(0x3b528b), Hex(0x21918c),
                                                Hex(0x5ec962), Hex(0xc9b21a)};
  t = std::clamp(t, 0.0, 1.0) * (anchors.size() - 1);
  const size_t i = std::min(static_cast<size_t>(t), anchors.size() - 2);
  const double s = t - i;
  const Colour& a = anchors[i];
  const Colour& b = anchors[i + 1];
  return {a.r + s * (b.r - a.r), a.g + s * (b.g - a.g), a.b + s * (b.b - a.b)};
}

// ---------------------------------------------------------------------------
// The drawing surface: SVG streams into memory; PNG draws to an image surface
// that is encoded into memory at the end. Either way the bytes reach the disk
// through WriteFileAtomically.

cairo_status_t AppendToString(void* closure, const unsigned char* data, unsigned int length) {
  static_cast<std::string*>(closure)->append(reinterpret_cast<const char*>(data), length);
  return CAIRO_STATUS_SUCCESS;
}

class Canvas {
 public:
  Canvas(FigureFormat format, const std::string& path, int width, int height)
      : format_(format), path_(path), width_(width), height_(height) {
    if (format == FigureFormat::kSvg) {
      surface_ = cairo_svg_surface_create_for_stream(AppendToString, &bytes_, width, height);
    } else {
      surface_ = cairo_image_surface_create(CAIRO_FORMAT_ARGB32, width, height);
    }
    cr_ = cairo_create(surface_);
    Check("create the drawing surface");
    cairo_set_source_rgb(cr_, 1, 1, 1);
    cairo_paint(cr_);
    cairo_select_font_face(cr_, kFontFace, CAIRO_FONT_SLANT_NORMAL, CAIRO_FONT_WEIGHT_NORMAL);
    cairo_set_line_join(cr_, CAIRO_LINE_JOIN_ROUND);
  }
  ~Canvas() {
    cairo_destroy(cr_);
    cairo_surface_destroy(surface_);
  }
  Canvas(const Canvas&) = delete;
  Canvas& operator=(const Canvas&) = delete;

  cairo_t* cr() const { return cr_; }
  int width() const { return width_; }
  int height() const { return height_; }

  void Save() {
    Check("draw the figure");
    if (format_ == FigureFormat::kSvg) {
      cairo_surface_finish(surface_);
      if (cairo_surface_status(surface_) != CAIRO_STATUS_SUCCESS) {
        Fail("finish the SVG", cairo_surface_status(surface_));
      }
    } else {
      cairo_surface_flush(surface_);
      const cairo_status_t status = cairo_surface_write_to_png_stream(surface_, AppendToString, &bytes_);
      if (status != CAIRO_STATUS_SUCCESS) Fail("encode the PNG", status);
    }
    WriteFileAtomically(path_, bytes_);
  }

 private:
  void Check(const char* step) const {
    if (cairo_status(cr_) != CAIRO_STATUS_SUCCESS) Fail(step, cairo_status(cr_));
    if (cairo_surface_status(surface_) != CAIRO_STATUS_SUCCESS) Fail(step, cairo_surface_status(surface_));
  }
  [[noreturn]] void Fail(const char* step, cairo_status_t status) const {
    throw InputError(path_ + ": cannot " + step + " (cairo: " + cairo_status_to_string(status) + ")");
  }

  FigureFormat format_;
  std::string path_;
  int width_, height_;
  std::string bytes_;
  cairo_surface_t* surface_ = nullptr;
  cairo_t* cr_ = nullptr;
};

void SetColour(cairo_t* cr, const Colour& c, double alpha = 1.0) {
  cairo_set_source_rgba(cr, c.r, c.g, c.b, alpha);
}

enum class Align { kLeft, kCentre, kRight };

// Text with its baseline at y (or centred vertically when centre_y), rotated
// by angle (radians) about the anchor.
void DrawText(cairo_t* cr, const std::string& text, double x, double y, double size, Align align,
              bool bold = false, bool centre_y = false, double angle = 0.0) {
  cairo_select_font_face(cr, kFontFace, CAIRO_FONT_SLANT_NORMAL,
                         bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, size);
  cairo_text_extents_t extents;
  cairo_text_extents(cr, text.c_str(), &extents);
  double dx = 0.0;
  if (align == Align::kCentre) dx = -extents.x_advance / 2;
  if (align == Align::kRight) dx = -extents.x_advance;
  const double dy = centre_y ? -(extents.y_bearing + extents.height / 2) : 0.0;
  cairo_save(cr);
  cairo_translate(cr, x, y);
  cairo_rotate(cr, angle);
  cairo_move_to(cr, dx, dy);
  cairo_show_text(cr, text.c_str());
  cairo_restore(cr);
}

double TextWidth(cairo_t* cr, const std::string& text, double size, bool bold = false) {
  cairo_select_font_face(cr, kFontFace, CAIRO_FONT_SLANT_NORMAL,
                         bold ? CAIRO_FONT_WEIGHT_BOLD : CAIRO_FONT_WEIGHT_NORMAL);
  cairo_set_font_size(cr, size);
  cairo_text_extents_t extents;
  cairo_text_extents(cr, text.c_str(), &extents);
  return extents.x_advance;
}

std::string FormatNumber(double value, int significant = 3) {
  if (std::abs(value) < 1e-12) return "0";
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.*g", significant, value);
  return buffer;
}

// Ticks at 1, 2 or 5 times a power of ten, about target_count of them.
std::vector<double> NiceTicks(double lo, double hi, int target_count) {
  const double raw = (hi - lo) / std::max(1, target_count);
  const double magnitude = std::pow(10.0, std::floor(std::log10(raw)));
  double step = magnitude;
  for (double factor : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    step = factor * magnitude;
    if (step >= raw) break;
  }
  std::vector<double> ticks;
  for (double t = std::ceil(lo / step - 1e-9) * step; t <= hi + 1e-9 * step; t += step) {
    ticks.push_back(std::abs(t) < 1e-12 * step ? 0.0 : t);
  }
  return ticks;
}

// An axis-aligned map from data coordinates to the page (y up in data,
// down on the page).
struct Frame {
  double left, top, width, height;      // page
  double x_lo, x_hi, y_lo, y_hi;        // data

  double X(double x) const { return left + (x - x_lo) / (x_hi - x_lo) * width; }
  double Y(double y) const { return top + (y_hi - y) / (y_hi - y_lo) * height; }
  void Clip(cairo_t* cr) const {
    cairo_rectangle(cr, left, top, width, height);
    cairo_clip(cr);
  }
};

void Polyline(cairo_t* cr, const Frame& frame, const Eigen::MatrixXd& x) {
  if (x.cols() == 0) return;
  cairo_move_to(cr, frame.X(x(0, 0)), frame.Y(x(1, 0)));
  for (Eigen::Index j = 1; j < x.cols(); ++j) cairo_line_to(cr, frame.X(x(0, j)), frame.Y(x(1, j)));
}

void StrokeTrajectories(cairo_t* cr, const Frame& frame, const std::vector<Eigen::MatrixXd>& paths,
                        const Colour& colour, double alpha, double width, const double* dash = nullptr,
                        int num_dash = 0) {
  cairo_save(cr);
  cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
  cairo_set_line_width(cr, width);
  cairo_set_dash(cr, dash, num_dash, 0.0);
  SetColour(cr, colour, alpha);
  for (const Eigen::MatrixXd& path : paths) {
    // A rollout that diverged can hold inf/NaN: draw its finite prefix.
    Eigen::Index n = 0;
    while (n < path.cols() && path.col(n).allFinite()) ++n;
    Polyline(cr, frame, path.leftCols(n));
    cairo_stroke(cr);
  }
  cairo_restore(cr);
}

void Disc(cairo_t* cr, double x, double y, double radius, const Colour& fill, const Colour& edge,
          double edge_width) {
  cairo_new_sub_path(cr);
  cairo_arc(cr, x, y, radius, 0, 2 * M_PI);
  SetColour(cr, fill);
  cairo_fill_preserve(cr);
  SetColour(cr, edge);
  cairo_set_line_width(cr, edge_width);
  cairo_stroke(cr);
}

// A five-pointed star: the goal.
void Star(cairo_t* cr, double x, double y, double radius, const Colour& fill) {
  for (int k = 0; k < 10; ++k) {
    const double r = (k % 2 == 0) ? radius : radius * 0.45;
    const double a = -M_PI / 2 + k * M_PI / 5;
    if (k == 0) {
      cairo_move_to(cr, x + r * std::cos(a), y + r * std::sin(a));
    } else {
      cairo_line_to(cr, x + r * std::cos(a), y + r * std::sin(a));
    }
  }
  cairo_close_path(cr);
  SetColour(cr, fill);
  cairo_fill_preserve(cr);
  cairo_set_source_rgb(cr, 1, 1, 1);
  cairo_set_line_width(cr, 1.2);
  cairo_stroke(cr);
}

// Frame border, ticks with labels and axis names.
void DrawAxes(cairo_t* cr, const Frame& frame, const std::string& x_label, const std::string& y_label) {
  const Colour ink = Hex(0x333333);
  cairo_save(cr);
  SetColour(cr, ink);
  cairo_set_line_width(cr, 1.0);
  cairo_rectangle(cr, frame.left, frame.top, frame.width, frame.height);
  cairo_stroke(cr);
  for (double t : NiceTicks(frame.x_lo, frame.x_hi, 6)) {
    const double px = frame.X(t);
    cairo_move_to(cr, px, frame.top + frame.height);
    cairo_line_to(cr, px, frame.top + frame.height + 5);
    cairo_stroke(cr);
    DrawText(cr, FormatNumber(t), px, frame.top + frame.height + 18, 11, Align::kCentre);
  }
  for (double t : NiceTicks(frame.y_lo, frame.y_hi, 6)) {
    const double py = frame.Y(t);
    cairo_move_to(cr, frame.left, py);
    cairo_line_to(cr, frame.left - 5, py);
    cairo_stroke(cr);
    DrawText(cr, FormatNumber(t), frame.left - 8, py, 11, Align::kRight, false, true);
  }
  DrawText(cr, x_label, frame.left + frame.width / 2, frame.top + frame.height + 36, 12, Align::kCentre);
  DrawText(cr, y_label, frame.left - 42, frame.top + frame.height / 2, 12, Align::kCentre, false, true,
           -M_PI / 2);
  cairo_restore(cr);
}

// One legend entry: a sample drawn by `sample` in a 26 x 12 box at (x, y -
// 6), then the label. Returns the x after the entry.
template <typename Sample>
double LegendEntry(cairo_t* cr, double x, double y, const std::string& label, Sample sample) {
  cairo_save(cr);
  sample(x, y);
  cairo_restore(cr);
  cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
  DrawText(cr, label, x + 32, y, 12, Align::kLeft, false, true);
  return x + 32 + TextWidth(cr, label, 12) + 22;
}

// A legend sample: a line segment of this colour, opacity and width.
auto LineSample(cairo_t* cr, const Colour& colour, double alpha, double width) {
  return [=](double sx, double sy) {
    cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
    cairo_set_line_width(cr, width);
    SetColour(cr, colour, alpha);
    cairo_move_to(cr, sx + 2, sy);
    cairo_line_to(cr, sx + 24, sy);
    cairo_stroke(cr);
  };
}

double LegendLine(cairo_t* cr, double x, double y, const std::string& label, const Colour& colour,
                  double alpha, double width) {
  return LegendEntry(cr, x, y, label, LineSample(cr, colour, alpha, width));
}

// The words of `text`, split at whitespace.
std::vector<std::string> Words(const std::string& text) {
  std::vector<std::string> words;
  std::istringstream stream(text);
  for (std::string word; stream >> word;) words.push_back(word);
  return words;
}

// `text` broken at spaces into lines at most max_width wide (a single word
// wider than that keeps a line of its own).
std::vector<std::string> WrapWords(cairo_t* cr, const std::string& text, double size, bool bold,
                                   double max_width) {
  std::vector<std::string> lines;
  for (const std::string& word : Words(text)) {
    if (!lines.empty() && TextWidth(cr, lines.back() + " " + word, size, bold) <= max_width) {
      lines.back() += " " + word;
    } else {
      lines.push_back(word);
    }
  }
  if (lines.empty()) lines.push_back("");
  return lines;
}

// Legend entries left to right from (left, y), wrapping to a new row before
// an entry would cross `right`, so a study with many methods (whose labels
// name every config key they differ in) keeps every entry on the page.
// Laid out on a page that is never saved, it only measures its rows.
class WrappingLegend {
 public:
  static constexpr double kRowHeight = 22;

  WrappingLegend(cairo_t* cr, double left, double y, double right)
      : cr_(cr), left_(left), right_(right), x_(left), y_(y), first_y_(y) {}

  template <typename Sample>
  void Add(const std::string& label, Sample sample) {
    if (x_ > left_ && x_ + 32 + TextWidth(cr_, label, 12) > right_) {
      x_ = left_;
      y_ += kRowHeight;
    }
    x_ = LegendEntry(cr_, x_, y_, label, sample);
  }
  // The page height the rows so far take beyond the first.
  double ExtraHeight() const { return y_ - first_y_; }

 private:
  cairo_t* cr_;
  double left_, right_, x_, y_, first_y_;
};

// ---------------------------------------------------------------------------
// Model figure: the potential on a grid, its contours, the streamlines.

// Values phi(i, j) at x = lo + i * step, y = lo + j * step (NaN where d(x)
// could not be computed).
struct ScalarGrid {
  double lo = 0.0, step = 0.0;
  int n = 0;
  Eigen::MatrixXd phi;
};

ScalarGrid PotentialGrid(LearnedSystem* system, double lo, double hi, int n) {
  ScalarGrid grid;
  grid.lo = lo;
  grid.n = n;
  grid.step = (hi - lo) / (n - 1);
  grid.phi.resize(n, n);
  const Eigen::VectorXd& z_star = system->LatentGoal();
  double x[2], z[2];
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      x[0] = lo + i * grid.step;
      x[1] = lo + j * grid.step;
      try {
        system->Map(x, z);
        grid.phi(i, j) = std::hypot(z[0] - z_star[0], z[1] - z_star[1]);
      } catch (const NumericalError&) {
        grid.phi(i, j) = kNaN;  // a cvodes failure: leave a hole in the contours
      }
    }
  }
  return grid;
}

struct Segment {
  double x0, y0, x1, y1;
};

// Marching squares for one level. Corners are "inside" when phi >= level;
// saddles (cases 5 and 10) are split by the mean of the four corners.
std::vector<Segment> ContourSegments(const ScalarGrid& grid, double level) {
  std::vector<Segment> segments;
  auto lerp = [level](double a, double b) { return (level - a) / (b - a); };
  for (int j = 0; j + 1 < grid.n; ++j) {
    for (int i = 0; i + 1 < grid.n; ++i) {
      // Corners counter-clockwise from bottom-left: v0 (i,j), v1 (i+1,j),
      // v2 (i+1,j+1), v3 (i,j+1).
      const double v[4] = {grid.phi(i, j), grid.phi(i + 1, j), grid.phi(i + 1, j + 1), grid.phi(i, j + 1)};
      if (!(std::isfinite(v[0]) && std::isfinite(v[1]) && std::isfinite(v[2]) && std::isfinite(v[3]))) {
        continue;
      }
      int index = 0;
      for (int k = 0; k < 4; ++k) index |= (v[k] >= level ? 1 : 0) << k;
      if (index == 0 || index == 15) continue;
      const double x = grid.lo + i * grid.step, y = grid.lo + j * grid.step, h = grid.step;
      // Crossing points on edges e0 (v0-v1, bottom), e1 (v1-v2, right),
      // e2 (v3-v2, top), e3 (v0-v3, left).
      auto point = [&](int edge, double* px, double* py) {
        switch (edge) {
          case 0: *px = x + h * lerp(v[0], v[1]); *py = y; break;
          case 1: *px = x + h; *py = y + h * lerp(v[1], v[2]); break;
          case 2: *px = x + h * lerp(v[3], v[2]); *py = y + h; break;
          default: *px = x; *py = y + h * lerp(v[0], v[3]); break;
        }
      };
      auto add = [&](int a, int b) {
        Segment s;
        point(a, &s.x0, &s.y0);
        point(b, &s.x1, &s.y1);
        segments.push_back(s);
      };
      const bool centre_inside = (v[0] + v[1] + v[2] + v[3]) / 4 >= level;
      switch (index) {
        case 1: case 14: add(3, 0); break;
        case 2: case 13: add(0, 1); break;
        case 3: case 12: add(3, 1); break;
        case 4: case 11: add(1, 2); break;
        case 6: case 9: add(0, 2); break;
        case 7: case 8: add(3, 2); break;
        case 5:  // v0, v2 inside
          if (centre_inside) { add(3, 2); add(0, 1); } else { add(3, 0); add(1, 2); }
          break;
        case 10:  // v1, v3 inside
          if (centre_inside) { add(3, 0); add(1, 2); } else { add(3, 2); add(0, 1); }
          break;
        default: break;
      }
    }
  }
  return segments;
}

// Points of finished streamlines binned in cells of the separation size, so
// that "is there a streamline within r of p" looks at 3 x 3 cells.
class OccupancyGrid {
 public:
  OccupancyGrid(double lo, double hi, double cell)
      : lo_(lo), cell_(cell), n_(std::max(1, static_cast<int>(std::ceil((hi - lo) / cell)))),
        cells_(static_cast<size_t>(n_) * n_) {}

  void Add(const Eigen::Vector2d& p) {
    cells_[Index(CellOf(p[0]), CellOf(p[1]))].push_back(p);
  }
  bool AnyWithin(const Eigen::Vector2d& p, double r) const {
    const int ci = CellOf(p[0]), cj = CellOf(p[1]);
    for (int j = std::max(0, cj - 1); j <= std::min(n_ - 1, cj + 1); ++j) {
      for (int i = std::max(0, ci - 1); i <= std::min(n_ - 1, ci + 1); ++i) {
        for (const Eigen::Vector2d& q : cells_[Index(i, j)]) {
          if ((q - p).squaredNorm() < r * r) return true;
        }
      }
    }
    return false;
  }

 private:
  int CellOf(double v) const { return std::clamp(static_cast<int>((v - lo_) / cell_), 0, n_ - 1); }
  size_t Index(int i, int j) const { return static_cast<size_t>(j) * n_ + i; }

  double lo_, cell_;
  int n_;
  std::vector<std::vector<Eigen::Vector2d>> cells_;
};

// The unit direction of f at p, or false where f is undefined or vanishes.
bool Direction(LearnedSystem* system, const Eigen::Vector2d& p, Eigen::Vector2d* u) {
  Eigen::Vector2d f;
  try {
    system->Velocity(p.data(), f.data());
  } catch (const NumericalError&) {
    return false;  // J(p) singular: the map folds here
  }
  const double norm = f.norm();
  if (!std::isfinite(norm) || norm < 1e-10) return false;
  *u = f / norm;
  return true;
}

// One direction (sign +1 along f, -1 against) of a streamline from seed.
std::vector<Eigen::Vector2d> TraceHalf(LearnedSystem* system, const Eigen::Vector2d& seed, double sign,
                                       double lo, double hi, double step, double stop_distance,
                                       const Eigen::Vector2d& goal, const OccupancyGrid& occupied,
                                       int max_steps) {
  std::vector<Eigen::Vector2d> points;
  Eigen::Vector2d p = seed, u1, u2;
  for (int k = 0; k < max_steps; ++k) {
    if (!Direction(system, p, &u1)) break;
    if (!Direction(system, p + 0.5 * step * sign * u1, &u2)) break;
    // A reversal within one step means a stationary point (or a fold) is
    // being crossed: stop instead of oscillating about it.
    if (u1.dot(u2) < 0.0) break;
    p += step * sign * u2;
    if (p[0] < lo || p[0] > hi || p[1] < lo || p[1] > hi) break;
    if (occupied.AnyWithin(p, stop_distance)) break;
    points.push_back(p);
    if ((p - goal).norm() < step) break;
  }
  return points;
}

std::vector<std::vector<Eigen::Vector2d>> Streamlines(LearnedSystem* system, double lo, double hi,
                                                      const Eigen::Vector2d& goal,
                                                      const ModelFigureOptions& options) {
  const double separation = options.streamline_separation * (hi - lo);
  const double step = 0.2 * separation;
  const int max_steps = static_cast<int>(4 * (hi - lo) / step);
  OccupancyGrid occupied(lo, hi, separation);
  std::vector<std::vector<Eigen::Vector2d>> lines;
  const int n = options.streamline_seeds;
  for (int j = 0; j < n; ++j) {
    for (int i = 0; i < n; ++i) {
      const Eigen::Vector2d seed(lo + (i + 0.5) * (hi - lo) / n, lo + (j + 0.5) * (hi - lo) / n);
      if (occupied.AnyWithin(seed, separation) || (seed - goal).norm() < separation) continue;
      // Lines stop at half the separation from finished ones, so they can
      // converge (towards the goal) without merging.
      std::vector<Eigen::Vector2d> backward =
          TraceHalf(system, seed, -1.0, lo, hi, step, 0.5 * separation, goal, occupied, max_steps);
      std::vector<Eigen::Vector2d> forward =
          TraceHalf(system, seed, +1.0, lo, hi, step, 0.5 * separation, goal, occupied, max_steps);
      std::vector<Eigen::Vector2d> line(backward.rbegin(), backward.rend());
      line.push_back(seed);
      line.insert(line.end(), forward.begin(), forward.end());
      // Short stubs are clutter, not information.
      if (static_cast<double>(line.size() - 1) * step < 2.0 * separation) continue;
      for (const Eigen::Vector2d& p : line) occupied.Add(p);
      lines.push_back(std::move(line));
    }
  }
  return lines;
}

// An arrowhead at the middle (by arc length) of a streamline, pointing along
// it, i.e. along f.
void Arrowhead(cairo_t* cr, const Frame& frame, const std::vector<Eigen::Vector2d>& line, double size) {
  double length = 0.0;
  for (size_t k = 1; k < line.size(); ++k) length += (line[k] - line[k - 1]).norm();
  double walked = 0.0;
  for (size_t k = 1; k < line.size(); ++k) {
    walked += (line[k] - line[k - 1]).norm();
    if (walked < length / 2) continue;
    const double x = frame.X(line[k][0]), y = frame.Y(line[k][1]);
    const double dx = frame.X(line[k][0]) - frame.X(line[k - 1][0]);
    const double dy = frame.Y(line[k][1]) - frame.Y(line[k - 1][1]);
    const double norm = std::hypot(dx, dy);
    if (norm == 0.0) return;
    const double ux = dx / norm, uy = dy / norm;
    cairo_move_to(cr, x + size * ux, y + size * uy);
    cairo_line_to(cr, x - size * ux + 0.6 * size * uy, y - size * uy - 0.6 * size * ux);
    cairo_line_to(cr, x - size * ux - 0.6 * size * uy, y - size * uy + 0.6 * size * ux);
    cairo_close_path(cr);
    cairo_fill(cr);
    return;
  }
}

// Levels spaced geometrically from phi_max / 25 up to phi_max: phi decays
// exponentially along the flow (|z - z*| ~ exp(-lambda t)), so equal ratios
// are roughly equal flow times, and the levels stay dense near the goal where
// the demonstrations end, instead of crowding the box corners.
double ContourLevel(double phi_max, int k, int num_levels) {
  if (num_levels <= 1) return phi_max;
  return phi_max * std::pow(25.0, (k - num_levels) / static_cast<double>(num_levels - 1));
}

std::string FlowDescription(const FlowSettings& flow) {
  std::string text = flow.integrator;
  if (flow.integrator != "cvodes") text += ", K = " + std::to_string(flow.steps);
  return text + ", T = " + FormatNumber(flow.horizon);
}

// ---------------------------------------------------------------------------
// Bar charts.

struct BarChart {
  std::string title, value_label;
  std::vector<std::string> groups, methods;
  Eigen::MatrixXd values;  // groups x methods; NaN = no bar
  bool log_scale = false;
  double baseline = 0.0;   // bars rise from here (1 for relative times)
  int separate_last_group = 0;  // draw a divider before the last group when 1
  int width = 0, height = 0;
};

std::vector<double> LogTicks(double lo, double hi) {
  std::vector<double> ticks;
  for (double decade = std::pow(10.0, std::floor(std::log10(lo))); decade <= hi * 1.0001; decade *= 10) {
    for (double factor : {1.0, 2.0, 5.0}) {
      const double t = decade * factor;
      if (t >= lo * 0.9999 && t <= hi * 1.0001) ticks.push_back(t);
    }
  }
  return ticks;
}

void DrawBarChart(const BarChart& chart, FigureFormat format, const std::string& path) {
  const size_t num_groups = chart.groups.size(), num_methods = chart.methods.size();
  Frame frame;
  frame.left = 78;
  frame.width = chart.width - frame.left - 20;
  // Laid out once to size the page (each extra legend row adds to the
  // height, so the bars keep theirs), then again to draw.
  auto add_legend = [&](cairo_t* cr, WrappingLegend& legend) {
    for (size_t m = 0; m < num_methods; ++m) {
      legend.Add(chart.methods[m], [&, cr](double sx, double sy) {
        SetColour(cr, MethodColour(m));
        cairo_rectangle(cr, sx + 6, sy - 6, 14, 12);
        cairo_fill(cr);
      });
    }
  };
  const Canvas scratch(FigureFormat::kPng, path, 1, 1);  // never saved: measures text
  WrappingLegend measured(scratch.cr(), frame.left, 52, frame.left + frame.width);
  add_legend(scratch.cr(), measured);
  const double legend_extra = measured.ExtraHeight();
  Canvas canvas(format, path, chart.width, chart.height + static_cast<int>(legend_extra));
  cairo_t* cr = canvas.cr();

  double label_width = 0.0;
  for (const std::string& g : chart.groups) label_width = std::max(label_width, TextWidth(cr, g, 11));
  // Group labels are rotated by 45 degrees below the axis.
  const double bottom = 24 + label_width * std::sqrt(0.5) + 14;
  cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
  DrawText(cr, chart.title, frame.left, 26, 16, Align::kLeft, true);
  WrappingLegend legend(cr, frame.left, 52, frame.left + frame.width);
  add_legend(cr, legend);
  frame.top = 74 + legend_extra;
  frame.height = chart.height + legend_extra - frame.top - bottom;
  if (frame.width < 50 || frame.height < 50) {
    throw InputError(path + ": the figure is too small for its labels (" + std::to_string(chart.width) +
                     " x " + std::to_string(chart.height) + ")");
  }
  frame.x_lo = 0.0;
  frame.x_hi = static_cast<double>(num_groups);

  double max_value = chart.baseline;
  for (Eigen::Index s = 0; s < chart.values.rows(); ++s) {
    for (Eigen::Index m = 0; m < chart.values.cols(); ++m) {
      if (std::isfinite(chart.values(s, m))) max_value = std::max(max_value, chart.values(s, m));
    }
  }
  std::vector<double> ticks;
  std::function<double(double)> y_of;
  if (chart.log_scale) {
    const double lo = chart.baseline;
    const double hi = std::max(max_value * 1.5, lo * 10);
    ticks = LogTicks(lo, hi);
    frame.y_lo = std::log10(lo);
    frame.y_hi = std::log10(hi);
    y_of = [frame](double v) { return frame.Y(std::log10(v)); };
  } else {
    // The axis ends at 1.5x the 95th percentile when a few bars rise far
    // above that (one diverged fit would flatten every other bar); those
    // bars are cut at the top and labelled with their value.
    std::vector<double> finite;
    for (Eigen::Index k = 0; k < chart.values.size(); ++k) {
      if (std::isfinite(chart.values.data()[k])) finite.push_back(chart.values.data()[k]);
    }
    double top = max_value;
    if (finite.size() >= 20) {
      std::sort(finite.begin(), finite.end());
      top = std::min(max_value, 1.5 * finite[(finite.size() * 95) / 100]);
    }
    const double hi = top > 0 ? top * 1.08 : 1.0;
    ticks = NiceTicks(0.0, hi, 6);
    frame.y_lo = 0.0;
    frame.y_hi = std::max(hi, ticks.back());
    y_of = [frame](double v) { return frame.Y(v); };
  }

  // Grid lines first, so bars cover them.
  cairo_set_line_width(cr, 0.8);
  for (double t : ticks) {
    cairo_set_source_rgb(cr, 0.88, 0.88, 0.88);
    cairo_move_to(cr, frame.left, y_of(t));
    cairo_line_to(cr, frame.left + frame.width, y_of(t));
    cairo_stroke(cr);
    cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
    DrawText(cr, chart.log_scale ? FormatNumber(t) + "x" : FormatNumber(t), frame.left - 8, y_of(t), 11,
             Align::kRight, false, true);
  }

  const double slot = frame.width / std::max<size_t>(1, num_groups);
  const double bar = 0.8 * slot / std::max<size_t>(1, num_methods);
  for (size_t s = 0; s < num_groups; ++s) {
    for (size_t m = 0; m < num_methods; ++m) {
      const double v = chart.values(s, m);
      if (!std::isfinite(v)) continue;
      const double x = frame.left + s * slot + 0.1 * slot + m * bar;
      const double y0 = y_of(chart.baseline);
      // At least 1.5 units tall, so a bar at the baseline (the fastest
      // method: 1x) stays visible.
      const double y1 = std::max(frame.top, std::min(y_of(std::max(v, chart.baseline)), y0 - 1.5));
      SetColour(cr, MethodColour(m));
      cairo_rectangle(cr, x, y1, bar * 0.92, y0 - y1);
      cairo_fill(cr);
      if (y_of(v) < frame.top) {  // cut at the axis' end
        cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
        DrawText(cr, FormatNumber(v), x + bar * 0.46, frame.top - 4, 10, Align::kCentre);
      }
    }
    cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
    DrawText(cr, chart.groups[s], frame.left + (s + 0.5) * slot + 4, frame.top + frame.height + 12, 11,
             Align::kRight, s + 1 == num_groups && chart.separate_last_group, false, -M_PI / 4);
  }
  if (chart.separate_last_group && num_groups > 1) {
    const double x = frame.left + (num_groups - 1) * slot;
    const double dash[] = {4.0, 3.0};
    cairo_save(cr);
    cairo_set_dash(cr, dash, 2, 0.0);
    cairo_set_source_rgb(cr, 0.5, 0.5, 0.5);
    cairo_move_to(cr, x, frame.top);
    cairo_line_to(cr, x, frame.top + frame.height);
    cairo_stroke(cr);
    cairo_restore(cr);
  }
  // Axis lines: left and bottom.
  cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
  cairo_set_line_width(cr, 1.0);
  cairo_move_to(cr, frame.left, frame.top);
  cairo_line_to(cr, frame.left, frame.top + frame.height);
  cairo_line_to(cr, frame.left + frame.width, frame.top + frame.height);
  cairo_stroke(cr);
  DrawText(cr, chart.value_label, 22, frame.top + frame.height / 2, 12, Align::kCentre, false, true,
           -M_PI / 2);
  canvas.Save();
}

void CheckComparison(const MethodComparison& c, const std::string& path) {
  if (c.shapes.empty() || c.methods.empty()) throw InputError(path + ": no shapes or no methods to plot");
  if (c.values.rows() != static_cast<Eigen::Index>(c.shapes.size()) ||
      c.values.cols() != static_cast<Eigen::Index>(c.methods.size())) {
    throw InputError(path + ": values are " + std::to_string(c.values.rows()) + " x " +
                     std::to_string(c.values.cols()) + ", expected shapes x methods = " +
                     std::to_string(c.shapes.size()) + " x " + std::to_string(c.methods.size()));
  }
  if (c.width < 200 || c.height < 200) throw InputError(path + ": figure size must be at least 200 x 200");
}

void CheckPaths(const std::vector<Eigen::MatrixXd>& paths, const std::string& what, const std::string& path) {
  for (const Eigen::MatrixXd& p : paths) {
    if (p.rows() != 2) {
      throw InputError(path + ": " + what + " must be 2 x n, got " + std::to_string(p.rows()) + " rows");
    }
  }
}

}  // namespace

std::string ToString(FigureFormat format) { return format == FigureFormat::kSvg ? "svg" : "png"; }

FigureFormat FigureFormatFromPath(const std::string& path) {
  const size_t dot = path.find_last_of('.');
  const size_t slash = path.find_last_of('/');
  std::string extension;
  if (dot != std::string::npos && (slash == std::string::npos || dot > slash)) {
    extension = path.substr(dot + 1);
    for (char& c : extension) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  }
  if (extension == "svg") return FigureFormat::kSvg;
  if (extension == "png") return FigureFormat::kPng;
  throw InputError(path + ": unknown figure format (the file name must end in .svg or .png)");
}

bool ModelFigureOptions::IsValid(std::string* error) const {
  auto fail = [error](const std::string& message) {
    if (error) *error = message;
    return false;
  };
  if (width < 200 || height < 240) return fail("figure size must be at least 200 x 240");
  if (width > 20000 || height > 20000) return fail("figure size must be at most 20000 x 20000");
  if (!(box_scale > 0.0) || !std::isfinite(box_scale)) return fail("box_scale must be positive");
  if (contour_resolution < 3 || contour_resolution > 2001) return fail("contour_resolution must be in [3, 2001]");
  if (contour_levels < 0 || contour_levels > 100) return fail("contour_levels must be in [0, 100]");
  if (streamline_seeds < 0 || streamline_seeds > 200) return fail("streamline_seeds must be in [0, 200]");
  if (!(streamline_separation > 0.0 && streamline_separation < 1.0)) {
    return fail("streamline_separation must be in (0, 1)");
  }
  return true;
}

void WriteModelFigure(const Model& model, const DemonstrationSet& demos, const EvaluationReport& report,
                      const std::string& path, const ModelFigureOptions& options) {
  const FigureFormat format = FigureFormatFromPath(path);
  std::string error;
  if (!options.IsValid(&error)) throw InputError(path + ": " + error);
  if (model.goal.size() != 2 || demos.Dim() != 2) {
    throw InputError(path + ": only two-dimensional models can be plotted (this one has d = " +
                     std::to_string(model.goal.size()) + ")");
  }
  if (report.rollouts.size() != demos.demos.size()) {
    throw InputError(path + ": the report has " + std::to_string(report.rollouts.size()) +
                     " rollouts for " + std::to_string(demos.demos.size()) + " demonstrations");
  }
  CheckPaths(report.rollouts, "rollouts", path);

  LearnedSystem system(CopyModel(model));
  const double half = 0.5 * options.box_scale;
  const double lo = -half, hi = half;
  const Eigen::Vector2d goal = model.goal;
  const ScalarGrid grid = PotentialGrid(&system, lo, hi, options.contour_resolution);
  std::vector<double> finite;
  for (Eigen::Index k = 0; k < grid.phi.size(); ++k) {
    if (std::isfinite(grid.phi.data()[k])) finite.push_back(grid.phi.data()[k]);
  }
  double phi_max = 0.0;
  if (!finite.empty()) {
    const size_t k = static_cast<size_t>(0.95 * (finite.size() - 1));
    std::nth_element(finite.begin(), finite.begin() + k, finite.end());
    phi_max = finite[k];
  }
  const auto lines = Streamlines(&system, lo, hi, goal, options);

  Canvas canvas(format, path, options.width, options.height);
  cairo_t* cr = canvas.cr();
  const double top = 78, legend_height = 96;
  const double side = std::min(options.width - 64.0 - 24.0, options.height - top - legend_height);
  Frame frame{64 + (options.width - 64.0 - 24.0 - side) / 2, top, side, side, lo, hi, lo, hi};

  cairo_save(cr);
  frame.Clip(cr);
  // Contours.
  cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
  cairo_set_line_width(cr, 1.1);
  for (int k = 1; k <= options.contour_levels && phi_max > 0.0; ++k) {
    const double level = ContourLevel(phi_max, k, options.contour_levels);
    SetColour(cr, Viridis((k - 1.0) / std::max(1, options.contour_levels - 1)), 0.75);
    for (const Segment& s : ContourSegments(grid, level)) {
      cairo_move_to(cr, frame.X(s.x0), frame.Y(s.y0));
      cairo_line_to(cr, frame.X(s.x1), frame.Y(s.y1));
    }
    cairo_stroke(cr);
  }
  // Streamlines with arrowheads.
  const Colour stream = Hex(0x8796a8);
  SetColour(cr, stream);
  cairo_set_line_width(cr, 0.8);
  for (const auto& line : lines) {
    cairo_move_to(cr, frame.X(line[0][0]), frame.Y(line[0][1]));
    for (size_t k = 1; k < line.size(); ++k) cairo_line_to(cr, frame.X(line[k][0]), frame.Y(line[k][1]));
    cairo_stroke(cr);
  }
  for (const auto& line : lines) Arrowhead(cr, frame, line, 4.0);
  // Demonstrations under reproductions.
  std::vector<Eigen::MatrixXd> demo_paths;
  for (const Demonstration& demo : demos.demos) demo_paths.push_back(demo.x);
  const Colour demo_grey = Hex(0x9a9a9a), reproduction = Hex(0xd62728), ink = Hex(0x222222);
  StrokeTrajectories(cr, frame, demo_paths, demo_grey, 0.85, 4.0);
  StrokeTrajectories(cr, frame, report.rollouts, reproduction, 1.0, 1.8);
  for (const Demonstration& demo : demos.demos) {
    if (demo.x.cols() > 0) Disc(cr, frame.X(demo.x(0, 0)), frame.Y(demo.x(1, 0)), 3.5, Hex(0xffffff), ink, 1.2);
  }
  Star(cr, frame.X(goal[0]), frame.Y(goal[1]), 9.0, ink);
  cairo_restore(cr);

  DrawAxes(cr, frame, "x1 (normalised)", "x2 (normalised)");
  cairo_set_source_rgb(cr, 0.1, 0.1, 0.1);
  DrawText(cr, demos.shape + ": " + model.field->Name() + " field, " + FlowDescription(model.flow),
           frame.left, 28, 17, Align::kLeft, true);
  std::string subtitle = std::to_string(demos.demos.size()) + " demonstrations, mean RMSE " +
                         FormatNumber(report.mean.rmse) + ", mean DTW " + FormatNumber(report.mean.dtw) +
                         ", final distance " + FormatNumber(report.mean.final_distance);
  cairo_set_source_rgb(cr, 0.3, 0.3, 0.3);
  DrawText(cr, subtitle, frame.left, 48, 12, Align::kLeft);
  if (!options.note.empty()) DrawText(cr, options.note, frame.left, 65, 12, Align::kLeft);

  const double legend_y = frame.top + frame.height + 62;
  double x = frame.left;
  x = LegendLine(cr, x, legend_y, "demonstration", demo_grey, 0.85, 4.0);
  x = LegendLine(cr, x, legend_y, "reproduction", reproduction, 1.0, 1.8);
  LegendLine(cr, x, legend_y, "streamline of f", stream, 1.0, 0.8);
  double x2 = frame.left;
  x2 = LegendLine(cr, x2, legend_y + 22,
                  "|d(x) - z*| = " + FormatNumber(ContourLevel(phi_max, 1, options.contour_levels), 2) +
                      " ... " + FormatNumber(phi_max, 2) + " (geometric)",
                  Viridis(0.5), 0.75, 1.4);
  x2 = LegendEntry(cr, x2, legend_y + 22, "goal", [&](double sx, double sy) { Star(cr, sx + 13, sy, 7.0, ink); });
  LegendEntry(cr, x2, legend_y + 22, "start", [&](double sx, double sy) {
    Disc(cr, sx + 13, sy, 3.5, Hex(0xffffff), ink, 1.2);
  });
  canvas.Save();
}

void WriteShapeGridFigure(const ShapeGrid& grid, const std::string& path) {
  const FigureFormat format = FigureFormatFromPath(path);
  if (grid.shapes.empty() || grid.methods.empty()) throw InputError(path + ": no shapes or no methods to plot");
  if (grid.panels.size() != grid.shapes.size()) {
    throw InputError(path + ": " + std::to_string(grid.panels.size()) + " panel rows for " +
                     std::to_string(grid.shapes.size()) + " shapes");
  }
  for (const auto& row : grid.panels) {
    if (row.size() != grid.methods.size()) {
      throw InputError(path + ": a panel row has " + std::to_string(row.size()) + " panels for " +
                       std::to_string(grid.methods.size()) + " methods");
    }
    for (const TrajectoryPanel& panel : row) {
      CheckPaths(panel.demonstrations, "demonstrations", path);
      CheckPaths(panel.reproductions, "reproductions", path);
    }
  }
  if (grid.panel_size < 40 || grid.panel_size > 2000) throw InputError(path + ": panel_size must be in [40, 2000]");

  const double gap = 10, panel = grid.panel_size;
  // Column headers are wrapped to their panel's width, bottom-aligned, in a
  // font small enough (down to 8 pt) for their longest word to fit.
  const Canvas scratch(FigureFormat::kPng, path, 1, 1);  // never saved: measures text
  const double header_width = panel + gap - 4;
  double header_size = 13;
  for (const std::string& method : grid.methods) {
    for (const std::string& word : Words(method)) {
      header_size = std::min(header_size, 13 * header_width / TextWidth(scratch.cr(), word, 13, true));
    }
  }
  header_size = std::max(header_size, 8.0);
  std::vector<std::vector<std::string>> headers;
  size_t header_lines = 1;
  for (const std::string& method : grid.methods) {
    headers.push_back(WrapWords(scratch.cr(), method, header_size, true, header_width));
    header_lines = std::max(header_lines, headers.back().size());
  }
  const double header_line_height = 16;
  const double left = 110, top = (grid.title.empty() ? 40 : 68) + (header_lines - 1) * header_line_height;
  const int width = static_cast<int>(left + grid.methods.size() * (panel + gap) + 10);
  const int height = static_cast<int>(top + grid.shapes.size() * (panel + gap) + 10);
  Canvas canvas(format, path, width, height);
  cairo_t* cr = canvas.cr();
  cairo_set_source_rgb(cr, 0.1, 0.1, 0.1);
  if (!grid.title.empty()) DrawText(cr, grid.title, 12, 28, 16, Align::kLeft, true);
  for (size_t m = 0; m < grid.methods.size(); ++m) {
    SetColour(cr, MethodColour(m));
    const std::vector<std::string>& lines = headers[m];
    for (size_t i = 0; i < lines.size(); ++i) {
      DrawText(cr, lines[i], left + m * (panel + gap) + panel / 2,
               top - 12 - (lines.size() - 1 - i) * header_line_height, header_size, Align::kCentre, true);
    }
  }
  const Colour demo_grey = Hex(0x9a9a9a), ink = Hex(0x222222);
  for (size_t s = 0; s < grid.shapes.size(); ++s) {
    const double y = top + s * (panel + gap);
    cairo_set_source_rgb(cr, 0.1, 0.1, 0.1);
    DrawText(cr, grid.shapes[s], left - 10, y + panel / 2, 12, Align::kRight, false, true);
    // One scale per row, from the row's demonstrations, so the methods of a
    // shape are compared on the same axes.
    double x_lo = std::numeric_limits<double>::infinity(), x_hi = -x_lo, y_lo = x_lo, y_hi = -x_lo;
    for (const TrajectoryPanel& p : grid.panels[s]) {
      for (const Eigen::MatrixXd& d : p.demonstrations) {
        if (d.cols() == 0 || !d.allFinite()) continue;
        x_lo = std::min(x_lo, d.row(0).minCoeff());
        x_hi = std::max(x_hi, d.row(0).maxCoeff());
        y_lo = std::min(y_lo, d.row(1).minCoeff());
        y_hi = std::max(y_hi, d.row(1).maxCoeff());
      }
    }
    if (!std::isfinite(x_lo)) x_lo = y_lo = -0.5, x_hi = y_hi = 0.5;
    const double half = 0.5 * 1.15 * std::max({x_hi - x_lo, y_hi - y_lo, 1e-6});
    const double cx = 0.5 * (x_lo + x_hi), cy = 0.5 * (y_lo + y_hi);
    for (size_t m = 0; m < grid.methods.size(); ++m) {
      const TrajectoryPanel& p = grid.panels[s][m];
      const Frame frame{left + m * (panel + gap), y, panel, panel, cx - half, cx + half, cy - half, cy + half};
      cairo_save(cr);
      cairo_set_source_rgb(cr, 0.975, 0.975, 0.975);
      cairo_rectangle(cr, frame.left, frame.top, frame.width, frame.height);
      cairo_fill(cr);
      frame.Clip(cr);
      StrokeTrajectories(cr, frame, p.demonstrations, demo_grey, 0.8, 3.0);
      StrokeTrajectories(cr, frame, p.reproductions, MethodColour(m), 1.0, 1.4);
      if (!p.demonstrations.empty() && p.demonstrations[0].cols() > 0) {
        const Eigen::MatrixXd& d = p.demonstrations[0];
        Star(cr, frame.X(d(0, d.cols() - 1)), frame.Y(d(1, d.cols() - 1)), 5.0, ink);
      }
      if (p.demonstrations.empty() && p.reproductions.empty()) {
        cairo_set_source_rgb(cr, 0.6, 0.6, 0.6);
        DrawText(cr, "no result", frame.left + panel / 2, frame.top + panel / 2, 11, Align::kCentre, false, true);
      }
      cairo_restore(cr);
      cairo_set_source_rgb(cr, 0.8, 0.8, 0.8);
      cairo_set_line_width(cr, 1.0);
      cairo_rectangle(cr, frame.left + 0.5, frame.top + 0.5, frame.width - 1, frame.height - 1);
      cairo_stroke(cr);
    }
  }
  canvas.Save();
}

void WriteRmseBarChart(const MethodComparison& rmse, const std::string& path) {
  const FigureFormat format = FigureFormatFromPath(path);
  CheckComparison(rmse, path);
  for (Eigen::Index k = 0; k < rmse.values.size(); ++k) {
    const double v = rmse.values.data()[k];
    if (!std::isnan(v) && !(v >= 0.0 && std::isfinite(v))) {
      throw InputError(path + ": RMSE values must be finite and non-negative (or NaN for none), got " +
                       FormatNumber(v));
    }
  }
  BarChart chart;
  chart.title = rmse.title.empty() ? "RMSE per shape" : rmse.title;
  chart.value_label = rmse.value_label.empty() ? "RMSE" : rmse.value_label;
  chart.groups = rmse.shapes;
  chart.methods = rmse.methods;
  chart.values = rmse.values;
  chart.width = rmse.width;
  chart.height = rmse.height;
  DrawBarChart(chart, format, path);
}

void WriteRelativeTimeBarChart(const MethodComparison& seconds, const std::string& path) {
  const FigureFormat format = FigureFormatFromPath(path);
  CheckComparison(seconds, path);
  const Eigen::Index num_shapes = seconds.values.rows(), num_methods = seconds.values.cols();
  BarChart chart;
  chart.values = Eigen::MatrixXd::Constant(num_shapes + 1, num_methods, kNaN);
  Eigen::VectorXd log_sum = Eigen::VectorXd::Zero(num_methods);
  Eigen::VectorXi count = Eigen::VectorXi::Zero(num_methods);
  for (Eigen::Index s = 0; s < num_shapes; ++s) {
    double fastest = std::numeric_limits<double>::infinity();
    for (Eigen::Index m = 0; m < num_methods; ++m) {
      const double v = seconds.values(s, m);
      if (std::isnan(v)) continue;
      if (!(v > 0.0 && std::isfinite(v))) {
        throw InputError(path + ": times must be finite and positive (or NaN for none), got " + FormatNumber(v) +
                         " for " + seconds.shapes[s] + ", " + seconds.methods[m]);
      }
      fastest = std::min(fastest, v);
    }
    for (Eigen::Index m = 0; m < num_methods; ++m) {
      const double v = seconds.values(s, m);
      if (std::isnan(v)) continue;
      chart.values(s, m) = v / fastest;
      log_sum[m] += std::log(v / fastest);
      ++count[m];
    }
  }
  for (Eigen::Index m = 0; m < num_methods; ++m) {
    if (count[m] > 0) chart.values(num_shapes, m) = std::exp(log_sum[m] / count[m]);
  }
  chart.title = seconds.title.empty() ? "Fit time relative to the fastest method" : seconds.title;
  chart.value_label = seconds.value_label.empty() ? "time / fastest time (log scale)" : seconds.value_label;
  chart.groups = seconds.shapes;
  chart.groups.push_back("geometric mean");
  chart.methods = seconds.methods;
  chart.log_scale = true;
  chart.baseline = 1.0;
  chart.separate_last_group = 1;
  chart.width = seconds.width;
  chart.height = seconds.height;
  DrawBarChart(chart, format, path);
}


namespace {

// ---------------------------------------------------------------------------
// Cost against time.

// "0.01", "5", "1e+04" read badly next to each other: decades outside
// [1e-3, 1e3] are written as powers.
std::string LogTickLabel(double value) {
  const double exponent = std::log10(value);
  if (value >= 1e-3 && value <= 1e3) return FormatNumber(value, 3);
  const double rounded = std::round(exponent);
  if (std::abs(exponent - rounded) < 1e-9) return "1e" + std::to_string(static_cast<int>(rounded));
  return FormatNumber(value, 2);
}

// A log10 range [lo, hi] of whole decades enclosing the positive values.
bool DecadeRange(const std::vector<double>& values, double* lo, double* hi) {
  double min_value = std::numeric_limits<double>::infinity(), max_value = 0.0;
  for (double v : values) {
    if (std::isfinite(v) && v > 0.0) {
      min_value = std::min(min_value, v);
      max_value = std::max(max_value, v);
    }
  }
  if (!std::isfinite(min_value)) return false;
  *lo = std::floor(std::log10(min_value));
  *hi = std::ceil(std::log10(max_value));
  if (*hi <= *lo) *hi = *lo + 1;
  return true;
}

// Decades, plus 2 and 5 between them when the range spans at most two.
std::vector<double> DecadeTicks(double log_lo, double log_hi) {
  if (log_hi - log_lo <= 2) return LogTicks(std::pow(10.0, log_lo), std::pow(10.0, log_hi));
  std::vector<double> ticks;
  const int stride = static_cast<int>(std::ceil((log_hi - log_lo) / 6.0));
  for (double e = log_lo; e <= log_hi + 1e-9; e += stride) ticks.push_back(std::pow(10.0, e));
  return ticks;
}

// The drawable entries of a trace: finite positive cost and finite time.
struct TracePoints {
  std::vector<double> seconds, cost;
};

TracePoints UsableEntries(const CostTrace& trace) {
  TracePoints points;
  for (Eigen::Index k = 0; k < trace.cost.size(); ++k) {
    if (std::isfinite(trace.cost[k]) && trace.cost[k] > 0.0 && std::isfinite(trace.seconds[k])) {
      points.seconds.push_back(trace.seconds[k]);
      points.cost.push_back(trace.cost[k]);
    }
  }
  return points;
}

void DrawCostPanel(cairo_t* cr, const CostVersusTime& figure, size_t s, double px, double py) {
  const double w = figure.panel_width, h = figure.panel_height;
  Frame frame;
  frame.left = px + 64;
  frame.top = py + 30;
  frame.width = w - 64 - 16;
  frame.height = h - 30 - 48;
  cairo_set_source_rgb(cr, 0.1, 0.1, 0.1);
  DrawText(cr, figure.shapes[s], frame.left + frame.width / 2, py + 20, 13, Align::kCentre, true);

  std::vector<TracePoints> traces;
  std::vector<double> all_seconds, all_cost;
  for (const CostTrace& trace : figure.traces[s]) {
    traces.push_back(UsableEntries(trace));
    all_seconds.insert(all_seconds.end(), traces.back().seconds.begin(), traces.back().seconds.end());
    all_cost.insert(all_cost.end(), traces.back().cost.begin(), traces.back().cost.end());
  }
  double t_lo = 0, t_hi = 0, c_lo = 0, c_hi = 0;
  const bool has_cost = DecadeRange(all_cost, &c_lo, &c_hi);
  if (!DecadeRange(all_seconds, &t_lo, &t_hi)) t_lo = -3, t_hi = 0;  // only times <= 0
  cairo_set_line_width(cr, 1.0);
  cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
  cairo_rectangle(cr, frame.left, frame.top, frame.width, frame.height);
  cairo_stroke(cr);
  if (!has_cost) {
    cairo_set_source_rgb(cr, 0.6, 0.6, 0.6);
    DrawText(cr, "no solver log", frame.left + frame.width / 2, frame.top + frame.height / 2, 11,
             Align::kCentre, false, true);
    return;
  }
  // A margin of 4% beyond the outer decades, so a value on a decade (a
  // cost of 1e-4) is not drawn on the frame.
  frame.x_lo = t_lo - 0.04 * (t_hi - t_lo);
  frame.x_hi = t_hi + 0.04 * (t_hi - t_lo);
  frame.y_lo = c_lo - 0.04 * (c_hi - c_lo);
  frame.y_hi = c_hi + 0.04 * (c_hi - c_lo);
  auto x_of = [&](double t) { return t > 0.0 ? frame.X(std::log10(t)) : frame.left; };
  auto y_of = [&](double c) { return frame.Y(std::log10(c)); };

  cairo_set_line_width(cr, 0.8);
  for (double t : DecadeTicks(t_lo, t_hi)) {
    cairo_set_source_rgb(cr, 0.88, 0.88, 0.88);
    cairo_move_to(cr, x_of(t), frame.top);
    cairo_line_to(cr, x_of(t), frame.top + frame.height);
    cairo_stroke(cr);
    cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
    DrawText(cr, LogTickLabel(t), x_of(t), frame.top + frame.height + 16, 10, Align::kCentre);
  }
  for (double c : DecadeTicks(c_lo, c_hi)) {
    cairo_set_source_rgb(cr, 0.88, 0.88, 0.88);
    cairo_move_to(cr, frame.left, y_of(c));
    cairo_line_to(cr, frame.left + frame.width, y_of(c));
    cairo_stroke(cr);
    cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
    DrawText(cr, LogTickLabel(c), frame.left - 6, y_of(c), 10, Align::kRight, false, true);
  }
  cairo_set_source_rgb(cr, 0.2, 0.2, 0.2);
  DrawText(cr, "solver wall time (s, log scale)", frame.left + frame.width / 2, frame.top + frame.height + 34,
           11, Align::kCentre);
  DrawText(cr, "cost C (log scale)", px + 14, frame.top + frame.height / 2, 11, Align::kCentre, false, true,
           -M_PI / 2);

  cairo_save(cr);
  cairo_rectangle(cr, frame.left - 6, frame.top - 6, frame.width + 12, frame.height + 12);
  cairo_clip(cr);
  // Lines, then warm-start circles, then final costs: a ridge result and the
  // LM fit it warm-started often share a point, and neither may hide the
  // other's final cost.
  for (size_t m = 0; m < traces.size(); ++m) {
    const TracePoints& p = traces[m];
    if (p.cost.empty()) continue;
    cairo_set_line_cap(cr, CAIRO_LINE_CAP_ROUND);
    cairo_set_line_width(cr, 1.8);
    SetColour(cr, MethodColour(m));
    cairo_move_to(cr, x_of(p.seconds[0]), y_of(p.cost[0]));
    for (size_t k = 1; k < p.cost.size(); ++k) cairo_line_to(cr, x_of(p.seconds[k]), y_of(p.cost[k]));
    cairo_stroke(cr);
  }
  for (size_t m = 0; m < traces.size(); ++m) {
    const TracePoints& p = traces[m];
    if (figure.traces[s][m].warm_started && p.cost.size() > 1) {
      Disc(cr, x_of(p.seconds[0]), y_of(p.cost[0]), 4.0, Hex(0xffffff), MethodColour(m), 1.6);
    }
  }
  for (size_t m = 0; m < traces.size(); ++m) {
    const TracePoints& p = traces[m];
    if (p.cost.empty()) continue;
    Disc(cr, x_of(p.seconds.back()), y_of(p.cost.back()), 4.0, MethodColour(m), Hex(0xffffff), 1.0);
  }
  cairo_restore(cr);
}

}  // namespace

void WriteCostVersusTimeFigure(const CostVersusTime& figure, const std::string& path) {
  const FigureFormat format = FigureFormatFromPath(path);
  if (figure.shapes.empty() || figure.methods.empty()) throw InputError(path + ": no shapes or no methods to plot");
  if (figure.traces.size() != figure.shapes.size()) {
    throw InputError(path + ": " + std::to_string(figure.traces.size()) + " panels of traces for " +
                     std::to_string(figure.shapes.size()) + " shapes");
  }
  for (size_t s = 0; s < figure.traces.size(); ++s) {
    if (figure.traces[s].size() != figure.methods.size()) {
      throw InputError(path + ": the panel of " + figure.shapes[s] + " has " +
                       std::to_string(figure.traces[s].size()) + " traces for " +
                       std::to_string(figure.methods.size()) + " methods");
    }
    for (const CostTrace& trace : figure.traces[s]) {
      if (trace.seconds.size() != trace.cost.size()) {
        throw InputError(path + ": a trace of " + figure.shapes[s] + " has " +
                         std::to_string(trace.seconds.size()) + " times for " +
                         std::to_string(trace.cost.size()) + " costs");
      }
    }
  }
  if (figure.columns < 1) throw InputError(path + ": columns must be at least 1");
  if (figure.panel_width < 160 || figure.panel_height < 140 || figure.panel_width > 4000 ||
      figure.panel_height > 4000) {
    throw InputError(path + ": panels must be between 160 x 140 and 4000 x 4000");
  }
  const size_t columns = std::min<size_t>(figure.columns, figure.shapes.size());
  const size_t rows = (figure.shapes.size() + columns - 1) / columns;
  bool any_warm_start = false;
  for (const auto& panel : figure.traces) {
    for (const CostTrace& trace : panel) any_warm_start = any_warm_start || trace.warm_started;
  }
  const double page_width = static_cast<double>(columns * figure.panel_width);
  // Laid out once to size the header, then again to draw.
  auto add_legend = [&](cairo_t* cr, WrappingLegend& legend) {
    for (size_t m = 0; m < figure.methods.size(); ++m) {
      legend.Add(figure.methods[m], LineSample(cr, MethodColour(m), 1.0, 1.8));
    }
    const Colour ink = Hex(0x333333);
    legend.Add("final cost", [&](double sx, double sy) { Disc(cr, sx + 13, sy, 4.0, ink, Hex(0xffffff), 1.0); });
    if (any_warm_start) {
      legend.Add("after the warm start",
                 [&](double sx, double sy) { Disc(cr, sx + 13, sy, 4.0, Hex(0xffffff), ink, 1.6); });
    }
  };
  const Canvas scratch(FigureFormat::kPng, path, 1, 1);  // never saved: measures text
  WrappingLegend measured(scratch.cr(), 16, 52, page_width - 16);
  add_legend(scratch.cr(), measured);
  const double header = 70 + measured.ExtraHeight();
  Canvas canvas(format, path, static_cast<int>(page_width), static_cast<int>(header + rows * figure.panel_height));
  cairo_t* cr = canvas.cr();
  cairo_set_source_rgb(cr, 0.1, 0.1, 0.1);
  DrawText(cr, figure.title.empty() ? "Solver cost against wall time" : figure.title, 16, 26, 16, Align::kLeft,
           true);
  WrappingLegend legend(cr, 16, 52, page_width - 16);
  add_legend(cr, legend);
  for (size_t s = 0; s < figure.shapes.size(); ++s) {
    DrawCostPanel(cr, figure, s, static_cast<double>((s % columns) * figure.panel_width),
                  header + static_cast<double>((s / columns) * figure.panel_height));
  }
  canvas.Save();
}

}  // namespace diffeoflow
