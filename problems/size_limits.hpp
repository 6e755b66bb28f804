#pragma once
// Limits on the sizes and counts that a model file, a fit configuration or
// a flag may ask for. They are checked where the value is read (with the
// file and the key in the message) and again by the constructors that
// allocate, so that no size reaches an allocation or an int product
// unchecked. Each is far above what a LASA fit uses and far below what
// would exhaust the memory of a workstation in one allocation.
#include <cstdint>

namespace diffeoflow {

inline constexpr int kMaxDim = 16;                    // state dimension d
inline constexpr int kMaxFeatures = 20000;            // RFF / IGK features m
inline constexpr int kMaxLayerWidth = 4096;           // one MLP layer
inline constexpr int kMaxHiddenLayers = 16;           // MLP hidden layers
inline constexpr long long kMaxFieldParameters = 4'000'000;  // P of any field
inline constexpr int kMaxSteps = 4096;                // RK steps K (steps, max_steps)
inline constexpr int kMaxThreads = 1024;
inline constexpr int kMaxGridPointsPerDim = 2000;     // collocation, check and certificate grids
inline constexpr double kMaxCertificateGridPoints = 4e6;  // resolution^d
inline constexpr int kMaxIterations = 10'000'000;     // LM iterations, Adam epochs, barrier rounds
// Every q-th raw LASA sample (lasa_downsample): at q = 16 a 1000-sample demo
// keeps 63 samples, still enough for the Savitzky-Golay window the
// preprocessing derives from that count (problems/data/preprocessing.hpp).
inline constexpr int kMaxLasaDownsample = 16;
// The flow time T of a model: h = T / K must stay a normal number and
// h V(x) finite for any field a fit can produce.
inline constexpr double kMinHorizon = 1e-9;
inline constexpr double kMaxHorizon = 1e9;

}  // namespace diffeoflow
