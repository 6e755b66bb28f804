#pragma once
// Shifted copies of the demonstrations, for a fit that is asked about
// starts it has not seen (the fit key start_augmentation; docs/design.md
// §2.4). A copy of demo x(t) is
//
//   x~(t) = x(t) + w(t) delta,   w = the fraction of the demo's arc length
//                                    still ahead at t (1 at the start, 0 at
//                                    the goal),
//
// with delta ~ N(0, diag(scale sigma)^2), sigma the per-coordinate standard
// deviation of the demos' starts: a start displaced by about as much as the
// starts differ, whose offset the motion sheds as it progresses and which
// arrives at the goal. Its velocities are the demo's plus delta dw/dt, dw/dt
// by central differences of w (one-sided at the first sample; the last
// velocity stays zero, like the demo's). A copy may keep only every
// stride-th sample (and its last, at the goal): every data term sums over
// samples, so such a copy weighs, and costs, about 1/stride of its demo.
#include <cstdint>

#include "problems/data/demonstrations.hpp"

namespace diffeoflow {

// Up to this many copies per demonstration (each adds the demo's samples to
// every data term of the fit).
inline constexpr int kMaxStartAugmentationCopies = 16;

// Up to this stride (a copy always keeps its first and last samples).
inline constexpr int kMaxStartAugmentationStride = 1000;

// demos followed by `copies` shifted copies of each (demo 0's copies first),
// each with every stride-th sample of its demo and the last, seeded.
// copies = 0 returns demos unchanged; std::invalid_argument for copies
// outside [0, kMaxStartAugmentationCopies], scale < 0 or not finite, stride
// outside [1, kMaxStartAugmentationStride], and fewer than two demonstrations
// when copies > 0 (sigma is then 0).
DemonstrationSet AugmentStarts(const DemonstrationSet& demos, int copies, double scale, int stride,
                               std::uint64_t seed);

}  // namespace diffeoflow
