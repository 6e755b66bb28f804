#include "problems/model/model.hpp"

#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>

#include "integrators/cvodes_flow.hpp"
#include "integrators/base/errors.hpp"
#include "integrators/explicit_rk_flow.hpp"
#include "problems/data/checked_input.hpp"
#include "problems/fields/igk_field.hpp"
#include "problems/fields/mlp_field.hpp"
#include "problems/fields/rff_field.hpp"
#include "problems/size_limits.hpp"

namespace diffeoflow {
namespace {

using nlohmann::json;

// Reads of a model file's keys, each naming the key's path on failure.
class Reader {
 public:
  Reader(const json& node, std::string path) : node_(node), path_(std::move(path)) {}

  Reader At(const std::string& key) const {
    if (!node_.is_object() || !node_.contains(key)) {
      throw InputError("missing key '" + Join(key) + "'");
    }
    return Reader(node_.at(key), Join(key));
  }
  bool Has(const std::string& key) const { return node_.is_object() && node_.contains(key); }

  double Real() const {
    if (!node_.is_number()) Fail("a number");
    const double value = node_.get<double>();
    if (!std::isfinite(value)) Fail("a finite number");
    return value;
  }
  long long Integer(long long min, long long max) const {
    return JsonInteger(node_, min, max, "key '" + path_ + "'");
  }
  std::uint64_t Unsigned() const {
    if (node_.is_number_unsigned()) return node_.get<std::uint64_t>();
    return static_cast<std::uint64_t>(Integer(0, std::numeric_limits<long long>::max()));
  }
  bool Boolean() const {
    if (!node_.is_boolean()) Fail("true or false");
    return node_.get<bool>();
  }
  std::string String() const {
    if (!node_.is_string()) Fail("a string");
    return node_.get<std::string>();
  }
  // A string naming a value of Enum (integrators/base/enum_names.hpp).
  template <NamedEnum Enum>
  Enum Choice() const {
    const std::string name = String();
    if (const std::optional<Enum> value = TryFromString<Enum>(name)) return *value;
    Fail("one of " + JoinedValueNames<Enum>(", ") + ", got '" + name + "'");
  }
  Eigen::VectorXd Vector(long long max_size) const {
    if (!node_.is_array()) Fail("an array of numbers");
    if (static_cast<long long>(node_.size()) > max_size) {
      Fail("at most " + std::to_string(max_size) + " numbers, got " + std::to_string(node_.size()));
    }
    Eigen::VectorXd v(node_.size());
    for (size_t i = 0; i < node_.size(); ++i) {
      if (!node_[i].is_number()) Fail("an array of numbers");
      v[static_cast<Eigen::Index>(i)] = node_[i].get<double>();
    }
    if (!v.allFinite()) Fail("finite numbers");
    return v;
  }
  Eigen::MatrixXd Matrix(long long max_rows, long long max_cols) const {
    if (!node_.is_array() || node_.empty()) Fail("a non-empty array of rows");
    if (static_cast<long long>(node_.size()) > max_rows) {
      Fail("at most " + std::to_string(max_rows) + " rows, got " + std::to_string(node_.size()));
    }
    const size_t cols = node_[0].is_array() ? node_[0].size() : 0;
    if (static_cast<long long>(cols) > max_cols) {
      Fail("rows of at most " + std::to_string(max_cols) + " numbers, got " + std::to_string(cols));
    }
    Eigen::MatrixXd m(node_.size(), cols);
    for (size_t r = 0; r < node_.size(); ++r) {
      const Eigen::VectorXd row =
          Reader(node_[r], path_ + "[" + std::to_string(r) + "]").Vector(max_cols);
      if (static_cast<size_t>(row.size()) != cols) Fail("rows of equal length");
      m.row(static_cast<Eigen::Index>(r)) = row.transpose();
    }
    return m;
  }
  [[noreturn]] void Fail(const std::string& expected) const {
    throw InputError("key '" + path_ + "': expected " + expected);
  }

 private:
  std::string Join(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  const json& node_;
  std::string path_;
};

json VectorToJson(const Eigen::VectorXd& v) { return json(std::vector<double>(v.data(), v.data() + v.size())); }

json MatrixToJson(const Eigen::MatrixXd& m) {
  json rows = json::array();
  for (Eigen::Index r = 0; r < m.rows(); ++r) rows.push_back(VectorToJson(m.row(r).transpose()));
  return rows;
}

void SetWeights(const Reader& field, VectorField* target) {
  const Eigen::VectorXd weights = field.At("weights").Vector(kMaxFieldParameters);
  if (weights.size() != target->NumParameters()) {
    field.At("weights").Fail(std::to_string(target->NumParameters()) + " weights, got " +
                             std::to_string(weights.size()));
  }
  target->SetParameters(weights);
}

}  // namespace

std::optional<RkScheme> FixedStepScheme(Integrator integrator) {
  switch (integrator) {
    case Integrator::kEuler: return RkScheme::kEuler;
    case Integrator::kRk4: return RkScheme::kRk4;
    case Integrator::kCvodes: return std::nullopt;
  }
  return std::nullopt;
}

std::unique_ptr<Flow> MakeFlow(const FlowSettings& settings, int num_threads) {
  if (const std::optional<RkScheme> scheme = FixedStepScheme(settings.integrator)) {
    ExplicitRkFlow::Options options;
    options.scheme = *scheme;
    options.steps = settings.steps;
    options.horizon = settings.horizon;
    options.num_threads = num_threads;
    return std::make_unique<ExplicitRkFlow>(options);
  }
  CvodesFlowOptions options;
  options.horizon = settings.horizon;
  options.rtol = settings.rtol;
  options.atol = settings.atol;
  options.num_threads = num_threads;
  return std::make_unique<CvodesFlow>(options);
}

json FieldToJson(const VectorField& field) {
  json out;
  out["type"] = field.Name();
  if (const auto* rff = dynamic_cast<const RffField*>(&field)) {
    out["l"] = rff->L();
    out["seed"] = rff->Seed();
    out["convention"] = ToString(rff->Convention());
    out["alpha"] = MatrixToJson(rff->Alpha());
    out["beta"] = VectorToJson(rff->Beta());
  } else if (const auto* igk = dynamic_cast<const IgkField*>(&field)) {
    out["l"] = igk->L();
    out["centres"] = MatrixToJson(igk->Centres());
  } else if (const auto* mlp = dynamic_cast<const MlpField*>(&field)) {
    out["layers"] = mlp->Layers();
    out["seed"] = mlp->Seed();
  } else {
    throw InputError("cannot save a field of type '" + field.Name() + "'");
  }
  out["weights"] = VectorToJson(field.Parameters());
  return out;
}

std::unique_ptr<VectorField> FieldFromJson(const json& node) {
  const Reader field(node, "field");
  std::unique_ptr<VectorField> result;
  switch (field.At("type").Choice<FieldType>()) {
    case FieldType::kRff:
      result = std::make_unique<RffField>(field.At("alpha").Matrix(kMaxFeatures, kMaxDim),
                                          field.At("beta").Vector(kMaxFeatures), field.At("l").Real(),
                                          field.At("seed").Unsigned(),
                                          field.At("convention").Choice<RffConvention>());
      break;
    case FieldType::kIgk:
      result = std::make_unique<IgkField>(field.At("centres").Matrix(kMaxFeatures, kMaxDim),
                                          field.At("l").Real());
      break;
    case FieldType::kMlp: {
      const Reader layers = field.At("layers");
      const Eigen::VectorXd values = layers.Vector(kMaxHiddenLayers + 2);
      std::vector<int> sizes;
      for (Eigen::Index l = 0; l < values.size(); ++l) {
        const long long max = l == 0 || l + 1 == values.size() ? kMaxDim : kMaxLayerWidth;
        sizes.push_back(static_cast<int>(
            JsonInteger(values[l], 1, max, "key 'field.layers[" + std::to_string(l) + "]'")));
      }
      result = std::make_unique<MlpField>(sizes, field.At("seed").Unsigned());
      break;
    }
  }
  SetWeights(field, result.get());
  return result;
}

json Model::ToJson() const {
  json out;
  out["format"] = "diffeoflow-model";
  // Version 1 files stay version 1; the rate needs a reader that knows it.
  out["version"] = latent.has_rate() ? kModelFormatVersion : kModelFormatVersionWithoutRate;
  out["dim"] = field->Dim();
  out["shape"] = shape;
  out["field"] = FieldToJson(*field);
  out["flow"] = {{"integrator", ToString(flow.integrator)},
                 {"steps", flow.steps},
                 {"horizon", flow.horizon},
                 {"rtol", flow.rtol},
                 {"atol", flow.atol}};
  out["latent"] = {{"learnable", latent.learnable()},
                   {"eps", latent.eps()},
                   {"L", MatrixToJson(latent.L())}};
  if (latent.has_rate()) out["latent"]["rate"] = {{"c", latent.rate_c()}, {"rho", latent.rate_rho()}};
  out["goal"] = VectorToJson(goal);
  out["normalisation"] = {{"min", VectorToJson(normalisation.min)},
                          {"max", VectorToJson(normalisation.max)}};
  out["provenance"] = provenance;
  return out;
}

Model Model::FromJson(const json& node, const std::string& source) {
  try {
    const Reader root(node, "");
    if (root.At("format").String() != "diffeoflow-model") root.At("format").Fail("'diffeoflow-model'");
    const long long version = root.At("version").Integer(0, std::numeric_limits<int>::max());
    if (version != kModelFormatVersion && version != kModelFormatVersionWithoutRate) {
      root.At("version").Fail("version " + std::to_string(kModelFormatVersionWithoutRate) + " or " +
                              std::to_string(kModelFormatVersion) + ", got " + std::to_string(version));
    }
    Model model;
    model.shape = root.At("shape").String();
    (void)root.At("field");  // names the key when it is missing
    model.field = FieldFromJson(node.at("field"));
    const int d = model.field->Dim();
    if (root.At("dim").Integer(1, kMaxDim) != d) root.At("dim").Fail("the field's dimension " + std::to_string(d));

    const Reader flow = root.At("flow");
    model.flow.integrator = flow.At("integrator").Choice<Integrator>();
    model.flow.steps = static_cast<int>(flow.At("steps").Integer(1, kMaxSteps));
    model.flow.horizon = flow.At("horizon").Real();
    if (!(model.flow.horizon >= kMinHorizon && model.flow.horizon <= kMaxHorizon)) {
      std::ostringstream expected;
      expected << "a flow time in [" << kMinHorizon << ", " << kMaxHorizon << "]";
      flow.At("horizon").Fail(expected.str());
    }
    model.flow.rtol = flow.At("rtol").Real();
    model.flow.atol = flow.At("atol").Real();
    MakeFlow(model.flow, 1);  // validates the settings

    const Reader latent = root.At("latent");
    if (latent.At("learnable").Boolean()) {
      model.latent =
          LatentDynamics(latent.At("L").Matrix(kMaxDim, kMaxDim), latent.At("eps").Real());
    } else {
      model.latent = LatentDynamics(d);
    }
    if (model.latent.Dim() != d) latent.At("L").Fail("a " + std::to_string(d) + " x " + std::to_string(d) + " matrix");
    if (latent.Has("rate")) {
      if (version == kModelFormatVersionWithoutRate) {
        latent.At("rate").Fail("no rate in a version " + std::to_string(version) + " file");
      }
      const Reader rate = latent.At("rate");
      const double c = rate.At("c").Real();
      const double rho = rate.At("rho").Real();
      if (!(c > 0.0 && c <= LatentDynamics::kMaxRateC)) rate.At("c").Fail("a number in (0, 1e6]");
      if (!(rho > 0.0)) rate.At("rho").Fail("a positive number");
      model.latent.EnableRate(c, rho);
    } else if (version == kModelFormatVersion) {
      latent.At("rate");  // names the missing key
    }

    model.goal = root.At("goal").Vector(kMaxDim);
    model.normalisation.min = root.At("normalisation").At("min").Vector(kMaxDim);
    model.normalisation.max = root.At("normalisation").At("max").Vector(kMaxDim);
    if (model.goal.size() != d) root.At("goal").Fail(std::to_string(d) + " numbers");
    if (model.normalisation.min.size() != d || model.normalisation.max.size() != d) {
      root.At("normalisation").Fail(std::to_string(d) + " numbers in min and max");
    }
    if (root.Has("provenance")) model.provenance = node.at("provenance");
    return model;
  } catch (const InputError& error) {
    throw InputError(source + ": " + error.what());
  } catch (const std::invalid_argument& error) {
    throw InputError(source + ": " + error.what());
  } catch (const nlohmann::json::exception& error) {
    throw InputError(source + ": not a valid model file (" + error.what() + ")");
  }
}

Model Model::Load(const std::string& path) { return FromJson(ReadJsonFile(path, "model file"), path); }

}  // namespace diffeoflow
