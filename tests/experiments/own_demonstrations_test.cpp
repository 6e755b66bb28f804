// Your own demonstrations end to end, in 3-D: a CSV made here from a known
// warp of a stable linear system, fitted through `demos`, evaluated and
// certified; the model's f in the file's units; eval and certify from the
// command line; the dimension check; sweeps over a demonstration file.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "experiments/analysis/certificate.hpp"
#include "experiments/analysis/evaluation.hpp"
#include "experiments/fitting/fit_pipeline.hpp"
#include "experiments/fitting/provenance.hpp"
#include "experiments/sweeps/sweep.hpp"
#include "integrators/base/errors.hpp"
#include "problems/model/learned_system.hpp"
#include "tests/support/cli.hpp"

namespace diffeoflow {
namespace {

using testing::CliResult;
using testing::Quote;
using testing::ReadAll;
using testing::RunCli;

namespace fs = std::filesystem;

// Ground truth in 3-D: zdot = -A z (A = diag(1, 1.4, 0.8), z* = 0) pulled
// back through phi = S3 o S2 o S1 o (x - x*), three shears, each a
// diffeomorphism of R^3 with a closed-form inverse:
//   S1: u = (y1, y2 + a sin(b y1), y3)
//   S2: v = (u1 + c sin(k u2), u2, u3)
//   S3: z = (v1, v2, v3 + e sin(g v1) cos(g v2))
// so x(t) = phi^-1(exp(-A t) z0). The file is in "user units":
// x_file = kScale x + kOffset, so that the normalisation has work to do.
struct Warp3d {
  static constexpr double a = 0.15, b = 5.0, c = 0.1, k = 4.0, e = 0.1, g = 4.0;
  static constexpr double kScale = 20.0;
  static Eigen::Vector3d Goal() { return Eigen::Vector3d(0.05, -0.1, 0.02); }
  static Eigen::Vector3d Offset() { return Eigen::Vector3d(100.0, -3.0, 7.0); }
  static Eigen::Vector3d Lambda() { return Eigen::Vector3d(1.0, 1.4, 0.8); }
  static Eigen::Vector3d Inverse(const Eigen::Vector3d& z) {
    const double v3 = z[2] - e * std::sin(g * z[0]) * std::cos(g * z[1]);
    const double u1 = z[0] - c * std::sin(k * z[1]);
    const double y2 = z[1] - a * std::sin(b * u1);
    return Eigen::Vector3d(u1, y2, v3) + Goal();
  }
  static Eigen::Vector3d Rollout(const Eigen::Vector3d& z0, double t) {
    return Inverse((-t * Lambda().array()).exp().matrix().cwiseProduct(z0));
  }
  static Eigen::Vector3d ToFile(const Eigen::Vector3d& x) { return kScale * x + Offset(); }
};

constexpr int kDemos = 5;
constexpr int kSamples = 60;
constexpr double kDt = 0.15;  // 9 time units: exp(-0.8 * 8.85) ~ 1e-3 of the start at the end

Eigen::Vector3d Start(int i) {
  // Latent starts on a sphere of radius 0.35, spread over one side.
  const double polar = 0.6 + 0.35 * i, azimuth = 0.4 + 0.9 * i;
  return 0.35 * Eigen::Vector3d(std::sin(polar) * std::cos(azimuth), std::sin(polar) * std::sin(azimuth),
                                std::cos(polar));
}

std::string Warp3dCsv() {
  std::ostringstream csv;
  csv.precision(17);
  csv << "demo,t,x1,x2,x3\n";
  for (int i = 0; i < kDemos; ++i) {
    for (int j = 0; j < kSamples; ++j) {
      const Eigen::Vector3d x = Warp3d::ToFile(Warp3d::Rollout(Start(i), j * kDt));
      csv << i << "," << j * kDt << "," << x[0] << "," << x[1] << "," << x[2] << "\n";
    }
  }
  return csv.str();
}

// Small enough for a unit test: 80 RFF features of width 5, 10 LM
// iterations, a 5^3 collocation grid, an 11^3 check grid, a 7^3
// certificate.
FitConfig SmallConfig(const std::string& demos) {
  FitConfig config;
  config.demos = demos;
  config.features = 80;
  config.width = 5.0;
  config.iterations = 10;
  config.threads = 2;
  config.collocation.points_per_dim = 5;
  config.barrier_check_points = 11;
  config.certify_resolution = 7;
  config.demos_options.goal = Warp3d::ToFile(Warp3d::Goal());
  return config;
}

const std::string kSmallFlags =
    " --features 80 --width 5 --iterations 10 --threads 2 --collocation-points 5"
    " --barrier-check-points 11 --certify-resolution 7";

class OwnDemonstrations3dTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    dir_ = new fs::path(fs::temp_directory_path() / ("diffeoflow_own3d_" + std::to_string(::getpid())));
    fs::remove_all(*dir_);
    fs::create_directories(*dir_);
    std::ofstream(*dir_ / "warp3d.csv") << Warp3dCsv();
    outcome_ = new FitOutcome(RunFit(SmallConfig(Csv())));
  }
  static void TearDownTestSuite() {
    delete outcome_;
    fs::remove_all(*dir_);
    delete dir_;
  }
  static std::string Csv() { return (*dir_ / "warp3d.csv").string(); }
  static fs::path* dir_;
  static FitOutcome* outcome_;
};
fs::path* OwnDemonstrations3dTest::dir_ = nullptr;
FitOutcome* OwnDemonstrations3dTest::outcome_ = nullptr;

TEST_F(OwnDemonstrations3dTest, TheModelRecordsTheFileTheUnitsAndTheGoal) {
  const Model& model = outcome_->model;
  ASSERT_EQ(model.goal.size(), 3);
  EXPECT_EQ(model.shape, "warp3d");
  EXPECT_EQ(model.provenance.at("data_source"), Csv());
  EXPECT_EQ(model.provenance.at("data_sha256"), Sha256OfFile(Csv()));
  EXPECT_EQ(model.provenance.at("config").at("demos"), Csv());
  // The normalisation is the file's range per coordinate, in file units.
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(INFINITY), hi = -lo;
  for (int i = 0; i < kDemos; ++i) {
    for (int j = 0; j < kSamples; ++j) {
      const Eigen::Vector3d x = Warp3d::ToFile(Warp3d::Rollout(Start(i), j * kDt));
      lo = lo.cwiseMin(x);
      hi = hi.cwiseMax(x);
    }
  }
  EXPECT_LT((model.normalisation.min - lo).norm(), 1e-9);
  EXPECT_LT((model.normalisation.max - hi).norm(), 1e-9);
  EXPECT_LT((model.normalisation.ToDataset(model.goal) - Warp3d::ToFile(Warp3d::Goal())).norm(), 1e-12);
}

TEST_F(OwnDemonstrations3dTest, TheFitReproducesTheDemonstrationsAndIsChecked) {
  ASSERT_TRUE(outcome_->summary.IsSolutionUsable()) << outcome_->summary.BriefReport();
  ASSERT_TRUE(outcome_->certificate.has_value());
  EXPECT_NE(outcome_->certificate->verdict, Verdict::kViolated) << outcome_->certificate->explanation;
  EXPECT_EQ(outcome_->certificate->grid_points, 7 * 7 * 7);
  const EvaluationReport fitted = EvaluateModel(outcome_->model, outcome_->demonstrations, 2);
  // The same model with V = 0 (d the identity, f = -A (x - x*)): the fit
  // must do much better than that straight-line baseline.
  Model identity = CopyModel(outcome_->model);
  identity.field->SetParameters(Eigen::VectorXd::Zero(identity.field->NumParameters()));
  const EvaluationReport baseline = EvaluateModel(identity, outcome_->demonstrations, 2);
  // The bounds sit at about twice what this fit reaches (the failure
  // message prints both), well below what a fit that does nothing reaches.
  EXPECT_LT(fitted.mean.rmse, 0.5 * baseline.mean.rmse)
      << "fit " << fitted.mean.rmse << ", identity map " << baseline.mean.rmse;
  EXPECT_LT(fitted.mean.rmse, 0.012);
  EXPECT_LT(fitted.mean.final_distance, 0.02) << fitted.mean.final_distance;
  EXPECT_TRUE(std::isnan(fitted.mean.swept_error_area));  // defined in the plane only
}

// f in file units against the ground truth's velocity in file units, by
// central differences of the true trajectory (h = 1e-5 in time: the
// trajectory is smooth, truncation ~1e-10 relative).
TEST_F(OwnDemonstrations3dTest, VelocityInFileUnitsFollowsTheTrueSystem) {
  LearnedSystem system(CopyModel(outcome_->model));
  double squared_error = 0.0, squared_speed = 0.0;
  const double h = 1e-5;
  for (int i = 0; i < kDemos; ++i) {
    for (int j = 0; j < kSamples / 2; ++j) {
      const double t = j * kDt;
      const Eigen::Vector3d x = Warp3d::ToFile(Warp3d::Rollout(Start(i), t));
      const Eigen::Vector3d truth = (Warp3d::ToFile(Warp3d::Rollout(Start(i), t + h)) -
                                     Warp3d::ToFile(Warp3d::Rollout(Start(i), t - h))) / (2 * h);
      Eigen::Vector3d f;
      system.VelocityInDataUnits(x.data(), f.data());
      squared_error += (f - truth).squaredNorm();
      squared_speed += truth.squaredNorm();
    }
  }
  // About twice the error this fit reaches; f in normalised units, or
  // scaled by the wrong range, is off by a factor of the ranges (~20).
  EXPECT_LT(std::sqrt(squared_error / squared_speed), 0.15);
}

TEST_F(OwnDemonstrations3dTest, TheCertificateInThreeDimensionsChecksTheWholeGrid) {
  CertificateOptions options;
  options.resolution = 5;
  const Certificate certificate = CertifyModel(outcome_->model, options);
  EXPECT_EQ(certificate.grid_points, 125);
  EXPECT_EQ(certificate.box_lower.size(), 3);
  EXPECT_EQ(certificate.box_lower, Eigen::Vector3d::Constant(-1.5));
  EXPECT_EQ(certificate.fraction_reaching_goal, 1.0) << certificate.explanation;
  // det J at the worst grid point, from the flow directly.
  const auto flow = MakeFlow(outcome_->model.flow, 1);
  FlowRequest request;
  FlowOutputs out;
  flow->Evaluate(*outcome_->model.field, certificate.worst_point, request, &out);
  const double det = Eigen::Map<const Eigen::Matrix3d>(out.J.col(0).data()).determinant();
  EXPECT_NEAR(certificate.min_det_J, det, 1e-12 * std::abs(det));
}

TEST_F(OwnDemonstrations3dTest, CommandLineFitEvalAndCertifyInTheFilesUnits) {
  const std::string model = (*dir_ / "cli.json").string();
  const Eigen::Vector3d goal = Warp3d::ToFile(Warp3d::Goal());
  std::ostringstream goal_text;
  goal_text.precision(17);
  goal_text << goal[0] << "," << goal[1] << "," << goal[2];
  const CliResult fit = RunCli("fit --demos " + Quote(Csv()) + " --demos-goal " + goal_text.str() + kSmallFlags +
                               " --out " + Quote(model));
  ASSERT_EQ(fit.exit_code, 0) << fit.out << fit.err;
  const CliResult eval = RunCli("eval " + Quote(model) + " --demos " + Quote(Csv()) + " --certify-resolution 5");
  EXPECT_EQ(eval.exit_code, 0) << eval.out << eval.err;
  EXPECT_NE(eval.out.find("on warp3d (5 demos, 300 points)"), std::string::npos) << eval.out;
  const CliResult certify = RunCli("certify " + Quote(model) + " --resolution 5");
  EXPECT_EQ(certify.exit_code, 0) << certify.out << certify.err;
  EXPECT_NE(certify.out.find("grid 5^3"), std::string::npos) << certify.out;
  // Without --demos, eval does not follow the path in the model file.
  const CliResult no_demos = RunCli("eval " + Quote(model) + " --no-certify");
  EXPECT_EQ(no_demos.exit_code, 1);
  EXPECT_NE(no_demos.err.find("pass --demos FILE"), std::string::npos) << no_demos.err;
  // A 2-D file against the 3-D model: one line naming the file and both d.
  const std::string flat = (*dir_ / "flat.csv").string();
  std::ofstream(flat) << "demo,t,x1,x2\n0,0,1,1\n0,1,0,0\n";
  const CliResult mismatch = RunCli("eval " + Quote(model) + " --demos " + Quote(flat) + " --no-certify");
  EXPECT_EQ(mismatch.exit_code, 1);
  EXPECT_NE(mismatch.err.find(flat + ": the demonstrations have d = 2, the model has d = 3"), std::string::npos)
      << mismatch.err;
  EXPECT_EQ(std::count(mismatch.err.begin(), mismatch.err.end(), '\n'), 1) << mismatch.err;
  // shape and demos together are refused before any work.
  const CliResult both = RunCli("fit --demos " + Quote(Csv()) + " --shape Angle --out " + Quote(model + ".x"));
  EXPECT_EQ(both.exit_code, 1);
  EXPECT_NE(both.err.find("'shape' and 'demos'"), std::string::npos) << both.err;
  EXPECT_FALSE(fs::exists(model + ".x"));
  // A bad file: exit 1, one line naming the file and the line, no model.
  const std::string ragged = (*dir_ / "ragged.csv").string();
  std::ofstream(ragged) << "demo,t,x1,x2,x3\n0,0,1,2,3\n0,1,1,2\n";
  const CliResult bad = RunCli("fit --demos " + Quote(ragged) + " --out " + Quote(model + ".y"));
  EXPECT_EQ(bad.exit_code, 1);
  EXPECT_NE(bad.err.find(ragged + ": line 3: 4 fields"), std::string::npos) << bad.err;
  EXPECT_FALSE(fs::exists(model + ".y"));
}

TEST(OwnDemonstrationsSweepTest, DemosIsAFitKeyWhosePointKeyFollowsTheFilesContents) {
  const fs::path dir = fs::temp_directory_path() / ("diffeoflow_own_sweep_" + std::to_string(::getpid()));
  fs::create_directories(dir);
  const std::string csv = (dir / "d.csv").string();
  std::ofstream(csv) << "demo,t,x1\n0,0,1\n0,1,0\n";
  const Study study = ParseStudy("demos = '" + csv + "'\nsolver = 'lm'\n[grid]\ndemos_smoothing_window = [0, 5]\n",
                                 "own.toml");
  const std::vector<StudyPoint> points = study.Expand();
  ASSERT_EQ(points.size(), 2u);
  EXPECT_EQ(points[1].config.demos, csv);
  EXPECT_EQ(points[1].config.demos_options.smoothing_window, 5);
  const std::string key = PointKey(points[0].config, "v1");
  std::ofstream(csv) << "demo,t,x1\n0,0,2\n0,1,0\n";
  EXPECT_NE(PointKey(points[0].config, "v1"), key) << "an edited file must not reuse old points";
  try {
    ParseStudy("demos = '" + csv + "'\nshapes = ['Angle']\n", "both.toml");
    ADD_FAILURE() << "demos with shapes accepted";
  } catch (const InputError& error) {
    EXPECT_NE(std::string(error.what()).find("both.toml"), std::string::npos) << error.what();
  }
  fs::remove_all(dir);
}

}  // namespace
}  // namespace diffeoflow
