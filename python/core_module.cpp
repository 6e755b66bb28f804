// diffeoflow._core: the C++ library seen from Python. The Python package
// (python/diffeoflow) wraps it; users never import _core themselves.
//
// Arrays: a point set is an (n, d) float64 array, C order, one point per
// row. That memory is exactly the column-major d x n matrix the library
// works on, so inputs are mapped without copying and outputs are written in
// place. A single point may be given as a (d,) array; the result is then
// 1-D too.
//
// The GIL is released around every computation; each Model serialises its
// own calls (its per-thread query systems are not thread-safe).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <algorithm>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "experiments/output/atomic_file.hpp"
#include "experiments/analysis/certificate.hpp"
#include "experiments/analysis/evaluation.hpp"
#include "experiments/fitting/fit_config.hpp"
#include "experiments/fitting/fit_pipeline.hpp"
#include "experiments/analysis/metrics.hpp"
#include "experiments/fitting/provenance.hpp"
#include "integrators/base/errors.hpp"
#include "integrators/base/parallel_for.hpp"
#include "problems/data/demonstration_file.hpp"
#include "problems/model/learned_system.hpp"
#include "problems/model/model.hpp"
#include "problems/data/shape_catalog.hpp"

namespace py = pybind11;

namespace diffeoflow {
namespace {

using InputArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

// The points of `array` ((n, d) or (d,)) as a d x n column-major view.
struct PointSet {
  Eigen::Map<const Eigen::MatrixXd> points;
  bool single;  // given as a (d,) array
};

PointSet AsPointSet(const InputArray& array, int d, const char* name) {
  const std::string where = std::string(name) + ": ";
  if (array.ndim() == 1) {
    if (array.shape(0) != d) {
      throw InputError(where + "a single point needs " + std::to_string(d) + " coordinates, not " +
                       std::to_string(array.shape(0)));
    }
    return {Eigen::Map<const Eigen::MatrixXd>(array.data(), d, 1), true};
  }
  if (array.ndim() != 2) {
    throw InputError(where + "expected an (n, " + std::to_string(d) + ") array, got " +
                     std::to_string(array.ndim()) + " dimensions");
  }
  if (array.shape(1) != d) {
    throw InputError(where + "expected an (n, " + std::to_string(d) + ") array (one point per row), got " +
                     std::to_string(array.shape(1)) + " columns");
  }
  if (array.shape(0) > std::numeric_limits<int>::max()) {
    throw InputError(where + "more than " + std::to_string(std::numeric_limits<int>::max()) + " points");
  }
  return {Eigen::Map<const Eigen::MatrixXd>(array.data(), d, array.shape(0)), false};
}

py::array_t<double> NewPointArray(Eigen::Index n, int d, bool single) {
  if (single) return py::array_t<double>(std::vector<py::ssize_t>{d});
  return py::array_t<double>(std::vector<py::ssize_t>{static_cast<py::ssize_t>(n), d});
}

Eigen::Map<Eigen::MatrixXd> Columns(py::array_t<double>& array, int d) {
  return Eigen::Map<Eigen::MatrixXd>(array.mutable_data(), d, array.size() / d);
}

int ResolveThreads(std::optional<int> threads, Eigen::Index n) {
  if (threads) {
    if (*threads < 1 || *threads > 1024) throw InputError("threads: expected an integer in [1, 1024]");
    return *threads;
  }
  // Below a few hundred points a second thread costs more than it saves.
  const int hardware = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  return static_cast<int>(std::clamp<Eigen::Index>(n / 256, 1, hardware));
}

// A loaded model and the query systems (one per thread) made from it.
class PyModel {
 public:
  explicit PyModel(Model model) : model_(std::move(model)) {}

  int Dim() const { return static_cast<int>(model_.goal.size()); }
  const Model& model() const { return model_; }

  py::array_t<double> Velocity(const InputArray& x, std::optional<int> threads) {
    const PointSet set = AsPointSet(x, Dim(), "x");
    py::array_t<double> f = NewPointArray(set.points.cols(), Dim(), set.single);
    Eigen::Map<Eigen::MatrixXd> out = Columns(f, Dim());
    const int num_threads = ResolveThreads(threads, set.points.cols());
    {
      py::gil_scoped_release release;
      std::lock_guard<std::mutex> lock(mutex_);
      ForEachPoint(set.points.cols(), num_threads, [&](LearnedSystem& system, Eigen::Index i) {
        system.Velocity(set.points.col(i).data(), out.col(i).data());
      });
    }
    return f;
  }

  // z = d(x), and when `jacobian`, J = dd/dx as an (n, d, d) array with
  // J[i, a, b] = dz_a / dx_b at point i.
  py::object Latent(const InputArray& x, bool jacobian, std::optional<int> threads) {
    const int d = Dim();
    const PointSet set = AsPointSet(x, d, "x");
    const Eigen::Index n = set.points.cols();
    py::array_t<double> z = NewPointArray(n, d, set.single);
    Eigen::Map<Eigen::MatrixXd> z_out = Columns(z, d);
    py::array_t<double> J;
    if (jacobian) {
      J = set.single ? py::array_t<double>(std::vector<py::ssize_t>{d, d})
                     : py::array_t<double>(std::vector<py::ssize_t>{static_cast<py::ssize_t>(n), d, d});
    }
    double* J_out = jacobian ? J.mutable_data() : nullptr;
    const int num_threads = ResolveThreads(threads, n);
    {
      py::gil_scoped_release release;
      std::lock_guard<std::mutex> lock(mutex_);
      ForEachPoint(n, num_threads, [&](LearnedSystem& system, Eigen::Index i) {
        if (!J_out) {
          system.Map(set.points.col(i).data(), z_out.col(i).data());
          return;
        }
        // Map writes J column-major; the array holds each point's J row-major.
        Eigen::Map<Eigen::MatrixXd> J_point(J_out + i * d * d, d, d);
        system.Map(set.points.col(i).data(), z_out.col(i).data(), J_point.data());
        J_point.transposeInPlace();
      });
    }
    if (jacobian) return py::make_tuple(z, J);
    return z;
  }

  py::tuple Rollout(const InputArray& x0, const InputArray& t) {
    const int d = Dim();
    const PointSet start = AsPointSet(x0, d, "x0");
    if (!start.single) throw InputError("x0: expected one point, a (" + std::to_string(d) + ",) array");
    if (t.ndim() != 1 || t.shape(0) < 1) throw InputError("t: expected a non-empty 1-D array of times");
    const Eigen::Map<const Eigen::VectorXd> times(t.data(), t.shape(0));
    for (Eigen::Index j = 0; j < times.size(); ++j) {
      if (!std::isfinite(times[j]) || times[j] < 0.0 || (j > 0 && times[j] < times[j - 1])) {
        throw InputError("t: times must be finite, >= 0 and non-decreasing (t[" + std::to_string(j) +
                         "] is not)");
      }
    }
    Reproduction reproduction;
    {
      py::gil_scoped_release release;
      std::lock_guard<std::mutex> lock(mutex_);
      reproduction = ReproduceFrom(model_, start.points.col(0), times);
    }
    py::array_t<double> path = NewPointArray(times.size(), d, false);
    Columns(path, d) = reproduction.path;
    return py::make_tuple(path, reproduction.method, reproduction.failures);
  }

  Certificate Certify(const CertificateOptions& options) {
    std::string error;
    if (!options.IsValid(&error)) throw InputError(error);
    py::gil_scoped_release release;
    std::lock_guard<std::mutex> lock(mutex_);
    return CertifyModel(model_, options);
  }

  void Save(const std::string& path) const {
    RequireWritableOutputPath(path);
    WriteFileAtomically(path, model_.ToJson().dump(1) + "\n");
  }

 private:
  // Runs body(system, i) for i in [0, n) on num_threads threads, each with
  // its own LearnedSystem; rethrows the first exception on the caller.
  template <typename Body>
  void ForEachPoint(Eigen::Index n, int num_threads, const Body& body) {
    num_threads = static_cast<int>(std::clamp<Eigen::Index>(num_threads, 1, std::max<Eigen::Index>(n, 1)));
    while (static_cast<int>(systems_.size()) < num_threads) {
      systems_.push_back(std::make_unique<LearnedSystem>(CopyModel(model_)));
    }
    ParallelFor(static_cast<int>(n), num_threads, [&](int begin, int end, int thread) {
      for (int i = begin; i < end; ++i) body(*systems_[thread], i);
    });
  }

  Model model_;
  std::mutex mutex_;
  std::vector<std::unique_ptr<LearnedSystem>> systems_;
};

// The label of demonstrations handed over as arrays: their source, and the
// `demos` key the model's provenance records (so that eval asks for a file).
constexpr const char* kArraysSource = "<arrays>";

// A fit from key/value text pairs, through the same key table as the
// command line and TOML files; with demos_csv, of those demonstrations (the
// CSV text of a demonstration file, capped, parsed and preprocessed as a
// file is, identified by its SHA-256) instead of a shape. `progress` (or
// None) is called with a dict per stage and solver iteration; returning
// False stops the fit (FitStopped).
// A KeyboardInterrupt stops it at the next iteration or stage and is
// re-raised.
std::unique_ptr<PyModel> Fit(const std::map<std::string, std::string>& keys,
                             const std::optional<std::string>& demos_csv, bool allow_unstable,
                             const py::object& progress) {
  FitConfig config;
  for (const auto& [key, value] : keys) config.SetKey(key, value);
  std::optional<DemonstrationSet> demos;
  if (demos_csv) {
    if (!config.demos.empty()) {
      throw InputError("give the demonstrations as arrays or as the key 'demos' (a file), not both");
    }
    if (demos_csv->size() > kMaxDemonstrationFileBytes) {
      throw InputError("demos: " + std::to_string(demos_csv->size()) + " bytes as CSV, more than the limit of " +
                       std::to_string(kMaxDemonstrationFileBytes) + " (the demonstration files' limit)");
    }
    config.SetKey("demos", kArraysSource);
    config.Validate();
    demos = PreprocessDemonstrations(ParseDemonstrationCsv(*demos_csv, kArraysSource), config.demos_options,
                                     "demos", kArraysSource);
    demos->data_sha256 = Sha256(*demos_csv);
  }
  std::exception_ptr python_error;
  const FitObserver observer = [&](const FitProgress& report) {
    py::gil_scoped_acquire acquire;
    try {
      if (PyErr_CheckSignals() != 0) throw py::error_already_set();
      if (progress.is_none()) return true;
      py::dict info;
      info["stage"] = report.stage;
      info["iteration"] = report.iteration.iteration;
      info["cost"] = report.iteration.cost;
      info["elapsed_seconds"] = report.iteration.elapsed_seconds;
      const py::object answer = progress(info);
      return answer.is_none() || answer.cast<bool>();
    } catch (...) {
      python_error = std::current_exception();
      return false;
    }
  };
  FitOutcome outcome;
  try {
    py::gil_scoped_release release;
    outcome = demos ? RunFit(config, std::move(*demos), observer) : RunFit(config, observer);
  } catch (const FitStopped&) {
    if (python_error) std::rethrow_exception(python_error);
    throw;
  }
  if (!outcome.summary.IsSolutionUsable()) {
    throw NumericalError("the solver failed (" + outcome.summary.message + "); no model");
  }
  if (outcome.certificate && outcome.certificate->verdict == Verdict::kViolated && !allow_unstable) {
    throw NumericalError(outcome.certificate->VerdictLine() +
                         "; no model (allow_unstable=True returns it anyway)");
  }
  return std::make_unique<PyModel>(std::move(outcome.model));
}

py::dict DemonstrationsToDict(const DemonstrationSet& set) {
  py::list demos;
  for (const Demonstration& demo : set.demos) {
    py::dict entry;
    const int d = static_cast<int>(demo.x.rows());
    py::array_t<double> x = NewPointArray(demo.x.cols(), d, false);
    Columns(x, d) = demo.x;
    py::array_t<double> x_dot = NewPointArray(demo.x_dot.cols(), d, false);
    Columns(x_dot, d) = demo.x_dot;
    entry["t"] = py::array_t<double>(demo.t.size(), demo.t.data());
    entry["x"] = x;
    entry["x_dot"] = x_dot;
    demos.append(entry);
  }
  py::dict out;
  out["shape"] = set.shape;
  out["source"] = set.source;
  out["multi_pattern"] = set.multi_pattern;
  out["dt"] = set.dt;
  out["demos"] = demos;
  out["goal"] = py::array_t<double>(set.goal.size(), set.goal.data());
  out["normalisation_min"] = py::array_t<double>(set.normalisation.min.size(), set.normalisation.min.data());
  out["normalisation_max"] = py::array_t<double>(set.normalisation.max.size(), set.normalisation.max.data());
  return out;
}

py::object JsonToPython(const nlohmann::json& json) {
  return py::module_::import("json").attr("loads")(json.dump());
}

Eigen::MatrixXd TrajectoryColumns(const InputArray& array, const char* name) {
  if (array.ndim() != 2 || array.shape(0) < 1 || array.shape(1) < 1) {
    throw InputError(std::string(name) + ": expected a non-empty (n, d) array");
  }
  return Eigen::Map<const Eigen::MatrixXd>(array.data(), array.shape(1), array.shape(0));
}

}  // namespace
}  // namespace diffeoflow

PYBIND11_MODULE(_core, module) {
  using namespace diffeoflow;
  module.doc() = "diffeoflow's C++ library; use the diffeoflow package instead.";
  module.attr("code_version") = CodeVersion();

  static py::exception<InputError> input_error(module, "InputError", PyExc_ValueError);
  static py::exception<NumericalError> numerical_error(module, "NumericalError", PyExc_ArithmeticError);
  static py::exception<FitStopped> fit_stopped(module, "FitStopped", PyExc_RuntimeError);
  py::register_exception_translator([](std::exception_ptr error) {
    try {
      if (error) std::rethrow_exception(error);
    } catch (const InputError& e) {
      input_error(e.what());
    } catch (const NumericalError& e) {
      numerical_error(e.what());
    } catch (const FitStopped& e) {
      fit_stopped(e.what());
    }
  });

  py::class_<CertificateOptions>(module, "CertificateOptions")
      .def(py::init<>())
      .def_readwrite("box_scale", &CertificateOptions::box_scale)
      .def_readwrite("resolution", &CertificateOptions::resolution)
      .def_readwrite("goal_tolerance", &CertificateOptions::goal_tolerance)
      .def_readwrite("time_constants", &CertificateOptions::time_constants)
      .def_readwrite("dt", &CertificateOptions::dt)
      .def_readwrite("early_stop_fraction", &CertificateOptions::early_stop_fraction)
      .def_readwrite("attractor_speed", &CertificateOptions::attractor_speed)
      .def_readwrite("attractor_radius", &CertificateOptions::attractor_radius)
      .def_readwrite("threads", &CertificateOptions::threads)
      .def_property(
          "rollout", [](const CertificateOptions& o) { return ToString(o.rollout); },
          [](CertificateOptions& o, const std::string& name) {
            o.rollout = FromString<RolloutMethod>(name);
          });

  py::class_<Certificate>(module, "Certificate")
      .def_property_readonly("report", [](const Certificate& c) { return FormatCertificateReport(c); })
      .def("to_dict", [](const Certificate& c) { return JsonToPython(ToJson(c)); });

  py::class_<PyModel>(module, "Model")
      .def_static("load", [](const std::string& path) { return std::make_unique<PyModel>(Model::Load(path)); })
      .def_property_readonly("dim", &PyModel::Dim)
      .def_property_readonly("shape", [](const PyModel& m) { return m.model().shape; })
      .def_property_readonly("goal", [](const PyModel& m) {
        return py::array_t<double>(m.model().goal.size(), m.model().goal.data());
      })
      .def_property_readonly("latent_matrix", [](const PyModel& m) {
        const Eigen::MatrixXd& A = m.model().latent.A();
        py::array_t<double> out(std::vector<py::ssize_t>{A.rows(), A.cols()});
        Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>>(
            out.mutable_data(), A.rows(), A.cols()) = A;
        return out;
      })
      .def_property_readonly("latent_rate",
                             [](const PyModel& m) -> py::object {
                               const LatentDynamics& latent = m.model().latent;
                               if (!latent.has_rate()) return py::none();
                               return py::make_tuple(latent.rate_c(), latent.rate_rho());
                             })
      .def("latent_rate_values",
           [](const PyModel& m, const InputArray& e) {
             // s(e) per row of latent offsets e = z - z*, LatentDynamics::Rate itself.
             const PointSet set = AsPointSet(e, m.Dim(), "e");
             py::array_t<double> s(set.points.cols());
             double* out = s.mutable_data();
             for (Eigen::Index i = 0; i < set.points.cols(); ++i) out[i] = m.model().latent.Rate(set.points.col(i));
             return s;
           },
           py::arg("e"))
      .def("to_json", [](const PyModel& m) { return m.model().ToJson().dump(); })
      .def("velocity", &PyModel::Velocity, py::arg("x"), py::arg("threads") = py::none())
      .def("latent", &PyModel::Latent, py::arg("x"), py::arg("jacobian") = false,
           py::arg("threads") = py::none())
      .def("rollout", &PyModel::Rollout, py::arg("x0"), py::arg("t"))
      .def("certify", &PyModel::Certify, py::arg("options"))
      .def("save", &PyModel::Save, py::arg("path"));

  module.def("fit", &Fit, py::arg("keys"), py::arg("demos_csv") = py::none(), py::arg("allow_unstable") = false,
             py::arg("progress") = py::none());
  module.def("fit_keys", &FitConfig::Keys);
  module.def("load_shape", [](const std::string& name, std::optional<std::string> data_dir) {
    return DemonstrationsToDict(LoadShape(name, data_dir));
  }, py::arg("name"), py::arg("data_dir") = py::none());
  module.def("shape_names", &ShapeNames);
  module.def("demo_metrics", [](const InputArray& reference, const InputArray& reproduction,
                                const InputArray& goal) {
    const Eigen::MatrixXd ref = TrajectoryColumns(reference, "reference");
    const Eigen::MatrixXd rep = TrajectoryColumns(reproduction, "reproduction");
    if (goal.ndim() != 1 || goal.shape(0) != ref.rows()) {
      throw InputError("goal: expected a (" + std::to_string(ref.rows()) + ",) array");
    }
    if (rep.rows() != ref.rows()) throw InputError("reproduction: its d differs from the reference's");
    const Eigen::Map<const Eigen::VectorXd> g(goal.data(), goal.shape(0));
    nlohmann::json out = ComputeDemoMetrics(ref, rep, g);
    return JsonToPython(out);
  }, py::arg("reference"), py::arg("reproduction"), py::arg("goal"));
}
