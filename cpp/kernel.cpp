// Compiled closed loop of taskspace_fsmc: whole rollouts of plant + task-space controller.
//
// It mirrors taskspace_fsmc/simulate.py, model.py and controllers/ operation by operation
// (same Pinocchio calls, same order of floating-point operations where it matters), so its
// trajectories agree with the Python path to round-off. Python samples the reference on the
// control grid and the disturbance at the integrator's stage times, and allocates every
// output array; this file only loops. A batch of gain sets is spread over std::threads with
// the GIL released; each thread owns its pinocchio::Data.

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include <pinocchio/multibody.hpp>
#include <pinocchio/spatial.hpp>
#include <pinocchio/algorithm/aba.hpp>
#include <pinocchio/algorithm/crba.hpp>
#include <pinocchio/algorithm/frames.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/algorithm/joint-configuration.hpp>
#include <pinocchio/algorithm/kinematics.hpp>
#include <pinocchio/algorithm/rnea.hpp>
#include <pinocchio/serialization.hpp>

#include <Eigen/Dense>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

namespace nb = nanobind;
using pinocchio::Data;
using pinocchio::Model;
using Eigen::MatrixXd;
using Eigen::VectorXd;
using Eigen::Map;
using RowMat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
// The argument types of the algorithms the wheel's libpinocchio_default instantiates: calls
// with these types link to the library instead of instantiating the algorithms here, which
// keeps this translation unit's compile time to about a minute.
using CRef = Eigen::Ref<const VectorXd>;
using Matrix6x = pinocchio::Data::Matrix6x;

using In1 = nb::ndarray<const double, nb::ndim<1>, nb::c_contig, nb::device::cpu>;
using In2 = nb::ndarray<const double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Out2 = nb::ndarray<double, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using Out3 = nb::ndarray<double, nb::ndim<3>, nb::c_contig, nb::device::cpu>;
using OutI2 = nb::ndarray<int64_t, nb::ndim<2>, nb::c_contig, nb::device::cpu>;
using InI1 = nb::ndarray<const int64_t, nb::ndim<1>, nb::c_contig, nb::device::cpu>;

namespace {

constexpr auto kWorld = pinocchio::LOCAL_WORLD_ALIGNED;

// Every array that crosses between Python and this file is laid out by one of the tables
// below (X-macros: the enum, the names and the sizes are written once) and the module exports
// the tables, so simulation/compiled.py reads the offsets instead of repeating them.

// The control laws (simulation/compiled.py maps controller classes to them by name).
#define TF_LAWS(X) X(sliding_sign) X(sliding_fuzzy) X(sliding_saturation) X(computed_torque_pd)
enum Law {
#define TF_ENUM(name) LAW_##name,
  TF_LAWS(TF_ENUM)
#undef TF_ENUM
  LAW_COUNT
};
const char * const kLawNames[] = {
#define TF_NAME(name) #name,
    TF_LAWS(TF_NAME)
#undef TF_NAME
};

// Why a rollout stopped (status[b, 0]); the tick is status[b, 1].
// `cancelled`: the caller set the stop flag (interrupted, or its check beside the run failed).
#define TF_STATUS(X) \
  X(ok) X(not_finite) X(joint_velocity) X(error_bound) X(singular) X(cancelled)
enum Status {
#define TF_ENUM(name) ST_##name,
  TF_STATUS(TF_ENUM)
#undef TF_ENUM
  ST_COUNT
};
const char * const kStatusNames[] = {
#define TF_NAME(name) #name,
    TF_STATUS(TF_NAME)
#undef TF_NAME
};

// The settings vector, one number per entry.
#define TF_SETTINGS(X)                                                                  \
  X(dt) X(substeps) X(integrator) X(n_steps) X(min_sigma) X(max_error) X(max_qd)         \
  X(settling) X(conv_tol) X(posture_kp) X(posture_kd) X(viscous) X(coulomb)             \
  X(coulomb_velocity) X(delay) X(ideal_plant) X(posture_compensate) X(limit_gain)       \
  X(anti_windup)
enum Setting {
#define TF_ENUM(name) S_##name,
  TF_SETTINGS(TF_ENUM)
#undef TF_ENUM
  S_COUNT
};
const char * const kSettingNames[] = {
#define TF_NAME(name) #name,
    TF_SETTINGS(TF_NAME)
#undef TF_NAME
};

// Sizes of the fields of a row: one number, nq, nv, n (task axes) or n * n.
enum Size { ONE, NQ, NV, NA, NN };
const char * const kSizeNames[] = {"1", "nq", "nv", "n", "n*n"};

// A packed gain set (one row of `gains`): every law reads the fields it needs.
#define TF_GAINS(X) X(lam, NA) X(K, NA) X(A, NN) X(gamma1, ONE) X(gamma2, ONE) X(phi, ONE) \
  X(kp, NA) X(kd, NA) X(windup_decay, NA)
// One tick of the time series (one row of `series[b]`).
#define TF_SERIES(X) X(q, NQ) X(qd, NV) X(x, NA) X(xdot, NA) X(e, NA) X(s, NA) X(F, NA)    \
  X(F_hat, NA) X(u, NV) X(tau_null, NV) X(sigma_min, ONE) X(lambda_condition, ONE)         \
  X(damping, ONE) X(tau, NV) X(windup_offset, NA)
// The running metrics of one rollout (one row of `metrics`).
#define TF_METRICS(X) X(max_abs_error, NA) X(max_abs_error_after_settling, NA)            \
  X(sum_error_norm_linear, ONE) X(sum_error_norm_angular, ONE) X(last_tick_above_tol, NA) \
  X(sum_u_squared, NV) X(peak_abs_u, NV) X(sum_u_second_difference_squared, NV)           \
  X(min_margin_lower, NV) X(min_margin_upper, NV) X(ticks_at_position_limit, NV)          \
  X(ticks_at_effort_limit, NV) X(peak_abs_tau, NV) X(peak_abs_tau_step, NV)              \
  X(peak_abs_qd, NV)
// The state at the tick where a rollout stopped (one row of `snapshot`).
#define TF_SNAPSHOT(X) X(sigma_min, ONE) X(q, NQ) X(qd, NV) X(u, NV) X(e, NA)
// The limits of one joint (one row of `plant_limits` / `controller_limits`, nv rows):
// q_index < 0 where the joint has no position limit; effort, velocity inf where none; zone:
// the width of the controller's joint-limit avoidance zone (taskspace_fsmc/limits.py).
#define TF_JOINT_LIMITS(X) X(q_index, ONE) X(lower, ONE) X(upper, ONE) X(effort, ONE)     \
  X(velocity, ONE) X(zone, ONE)

#define TF_FIELD_ROW(name, size) {#name, size},
struct FieldSpec { const char * name; Size size; };

enum GainField {
#define TF_G(name, size) G_##name,
  TF_GAINS(TF_G)
#undef TF_G
  G_COUNT
};
const FieldSpec kGainFields[] = {TF_GAINS(TF_FIELD_ROW)};
enum SeriesField {
#define TF_R(name, size) R_##name,
  TF_SERIES(TF_R)
#undef TF_R
  R_COUNT
};
const FieldSpec kSeriesFields[] = {TF_SERIES(TF_FIELD_ROW)};
enum MetricField {
#define TF_M(name, size) M_##name,
  TF_METRICS(TF_M)
#undef TF_M
  M_COUNT
};
const FieldSpec kMetricFields[] = {TF_METRICS(TF_FIELD_ROW)};
enum SnapshotField {
#define TF_P(name, size) P_##name,
  TF_SNAPSHOT(TF_P)
#undef TF_P
  P_COUNT
};
const FieldSpec kSnapshotFields[] = {TF_SNAPSHOT(TF_FIELD_ROW)};
enum JointLimitField {
#define TF_L(name, size) L_##name,
  TF_JOINT_LIMITS(TF_L)
#undef TF_L
  L_COUNT
};
const FieldSpec kJointLimitFields[] = {TF_JOINT_LIMITS(TF_FIELD_ROW)};

// Offsets of a table's fields for one problem's sizes; offset[count] is the row width.
template <int Count>
struct Layout {
  int offset[Count + 1];
  Layout(const FieldSpec * fields, int nq, int nv, int n) {
    offset[0] = 0;
    for (int i = 0; i < Count; ++i) {
      const Size z = fields[i].size;
      const int len = z == ONE ? 1 : z == NQ ? nq : z == NV ? nv : z == NA ? n : n * n;
      offset[i + 1] = offset[i] + len;
    }
  }
  int operator[](int field) const { return offset[field]; }
  int width() const { return offset[Count]; }
};
using GainLayout = Layout<G_COUNT>;
using SeriesLayout = Layout<R_COUNT>;
using MetricLayout = Layout<M_COUNT>;
using SnapshotLayout = Layout<P_COUNT>;
using JointLimitLayout = Layout<L_COUNT>;

Model load_model(const std::string & text) {
  Model m;
  m.loadFromString(text);
  return m;
}

// sigma_min of a (rows x nv) matrix, rows <= nv: numpy's svd(..)[-1], as the square root of
// the smallest eigenvalue of the Gram matrix J J^T (its relative error, eps cond(J)^2, is
// 1e-12 or less for the tasks here; the SVD costs several times more).
template <int Size>
double smallest_eigenvalue(const MatrixXd & gram) {
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix<double, Size, Size>> eig(
      Eigen::Matrix<double, Size, Size>(gram), Eigen::EigenvaluesOnly);
  return eig.eigenvalues()(0);
}

double sigma_min(Eigen::SelfAdjointEigenSolver<MatrixXd> & eig, MatrixXd & gram,
                 const MatrixXd & J) {
  gram.noalias() = J * J.transpose();
  double lmin;
  if (gram.rows() == 2) {
    lmin = smallest_eigenvalue<2>(gram);  // fixed sizes: no allocation, unrolled
  } else if (gram.rows() == 3) {
    lmin = smallest_eigenvalue<3>(gram);
  } else {
    eig.compute(gram, Eigen::EigenvaluesOnly);
    lmin = eig.eigenvalues()(0);
  }
  return std::sqrt(std::max(lmin, 0.0));
}

// zmf of fuzzy.py: 1 below a, 0 above b, two quadratic pieces meeting at (a + b) / 2.
double zmf(double s, double a, double b) {
  const double w = b - a;
  const double mid = 0.5 * (a + b);
  if (s <= a) return 1.0;
  if (s <= mid) { const double r = (s - a) / w; return 1.0 - 2.0 * (r * r); }
  if (s <= b) { const double r = (s - b) / w; return 2.0 * (r * r); }
  return 0.0;
}

double fuzzy_switch(double s, double g1, double g2) {
  const double mu1 = zmf(s, -g1, g1);
  const double mu2 = 1.0 - zmf(s, -g2, g2);
  return (mu2 - mu1) / (mu1 + mu2);
}

double sgn(double s) { return s > 0 ? 1.0 : (s < 0 ? -1.0 : 0.0); }

struct Problem {
  Model plant, est;
  pinocchio::FrameIndex fid_plant, fid_est;
  std::vector<int> rows;            // rows of the 6-D frame motion, in task order
  std::vector<int> lin, rot;        // task indices of position / orientation rows
  double damping_threshold, damping;
  int n, nq, nv;

  Problem(const std::string & plant_text, const std::string & est_text, int fp, int fe,
          std::vector<int> rows_, double thr, double damp)
      : plant(load_model(plant_text)), est(load_model(est_text)), fid_plant(fp), fid_est(fe),
        rows(std::move(rows_)), damping_threshold(thr), damping(damp) {
    n = static_cast<int>(rows.size());
    nq = plant.nq;
    nv = plant.nv;
    if (est.nq != nq || est.nv != nv)
      throw std::invalid_argument("plant and estimated models differ in nq/nv");
    if (fp < 0 || fp >= static_cast<int>(plant.frames.size()) || fe < 0 ||
        fe >= static_cast<int>(est.frames.size()))
      throw std::invalid_argument("frame id out of range");
    for (int i = 0; i < n; ++i) {
      if (rows[i] < 0 || rows[i] > 5) throw std::invalid_argument("task row out of [0, 6)");
      (rows[i] < 3 ? lin : rot).push_back(i);
    }
  }
};

// Everything one rollout reads; shared by all threads (read only).
struct Inputs {
  int law;
  const double * gains;  // (B, gains width): rows laid out by kGainFields
  int P;
  const double * settings;
  const double * q0;
  const double * qd0;
  const double * xr;  // (N+1, n) reference x_d, xdot_d, xddot_d
  const double * xdr;
  const double * xddr;
  const double * Rr;    // (N+1, 9) desired rotation (row-major), or null without orientation
  const double * dist;  // (N * substeps * stages, n) disturbance at the stage times
  const double * torque_limit;  // nv or null
  const double * force_limit;   // n or null
  const double * posture;       // nq or null (then q0)
  const double * noise;         // (N+1, 12): position, velocity, rotation noise; or null
  const double * plant_limits;  // (nv, LW): kJointLimitFields of the plant's joints
  const double * ctrl_limits;   // (nv, LW): the same of the controller's model
  const double * torque_rate_limit;  // nv (N m/s) or null
  double * series;              // (B, N+1, W) or null: rows laid out by kSeriesFields
  double * metrics;             // (B, MW): kMetricFields
  int64_t * status;             // (B, 2): status, tick
  double * snapshot;            // (B, SW): kSnapshotFields, at the failing tick
  const int64_t * stop;         // nonzero: stop every rollout (written by a Python thread)
  GainLayout gl;
  SeriesLayout sl;
  MetricLayout ml;
  SnapshotLayout pl;
  JointLimitLayout jl;
};

// Workspace of one thread.
struct Work {
  Data dp, de;  // plant data, estimated-model data
  Matrix6x J6;
  MatrixXd Jp, J, M, MinvJT, lam, lam_raw, L2, Dd, D, A, JbarT;
  VectorXd q, qd, u, tau, zero, h, jdqd, F, s, e, edot, rhs, tau0, tmp, tau_null, Hx, Fhat,
      sw, y, acc0, u_prev1, u_prev2, ta, ta_prev, u_cmd, u_last, z, e_prev, ec, la, qd_free,
      lam_s, b_s;
  MatrixXd Minv, A_s;
  std::vector<int> side, S;
  std::vector<char> outward;
  Eigen::JacobiSVD<MatrixXd> svd_l;
  Eigen::SelfAdjointEigenSolver<MatrixXd> eig;
  MatrixXd gram;
  VectorXd u_loop;  // Tick: the command after the loop's own limits
  double mu2 = 0.0, sigma_est = 0.0;  // of the last control_step
  VectorXd a1, a2, a3, a4, v2, v3, v4, q2, q3, q4, qn, qdn, dq;
  Eigen::LLT<MatrixXd> llM;  // M is SPD; numpy's LU and this differ by round-off only
  Eigen::PartialPivLU<MatrixXd> luL;
  MatrixXd eye;
  Work(const Problem & p)
      : dp(p.plant), de(p.est), J6(6, p.nv), Jp(p.n, p.nv), J(p.n, p.nv), M(p.nv, p.nv),
        MinvJT(p.nv, p.n), lam(p.n, p.n), lam_raw(p.n, p.n), L2(p.n, p.n), Dd(p.n, p.n),
        D(p.n, p.n), A(p.n, p.n), JbarT(p.n, p.nv), q(p.nq), qd(p.nv),
        u(p.nv), tau(p.nv), zero(VectorXd::Zero(p.nv)), h(p.nv), jdqd(p.n), F(p.n), s(p.n),
        e(p.n), edot(p.n), rhs(p.n), tau0(p.nv), tmp(p.n), tau_null(p.nv), Hx(p.n),
        Fhat(p.n), sw(p.n), y(p.n), acc0(p.nv), u_prev1(p.nv), u_prev2(p.nv),
        svd_l(p.n, p.n), eig(p.n), gram(p.n, p.n), a1(p.nv),
        a2(p.nv), a3(p.nv), a4(p.nv), v2(p.nv), v3(p.nv), v4(p.nv), q2(p.nq), q3(p.nq),
        q4(p.nq), qn(p.nq), qdn(p.nv), dq(p.nv), llM(p.nv), luL(p.n),
        eye(MatrixXd::Identity(p.n, p.n)) {
    for (VectorXd * v : {&ta, &ta_prev, &u_cmd, &u_last, &la, &qd_free}) v->setZero(p.nv);
    for (VectorXd * v : {&z, &e_prev, &ec}) v->setZero(p.n);
    Minv.setZero(p.nv, p.nv);
    side.assign(p.nv, 0);
    outward.assign(p.nv, 0);
  }
};

struct Measurement {
  Eigen::Vector3d pos;
  Eigen::Matrix3d R;
  Eigen::Matrix<double, 6, 1> vel;
};

// J of the plant at q into J: selected rows of the world-aligned frame Jacobian
// (model.jacobian); J6 and d are the caller's workspace.
void task_jacobian(const Problem & p, Data & d, Matrix6x & J6, const VectorXd & q,
                   MatrixXd & J) {
  J6.setZero();
  pinocchio::computeFrameJacobian(p.plant, d, q, p.fid_plant, kWorld, J6);  // VectorXs
  for (int i = 0; i < p.n; ++i) J.row(i) = J6.row(p.rows[i]);
}

void plant_jacobian(const Problem & p, Work & w, const VectorXd & q) {
  task_jacobian(p, w.dp, w.J6, q, w.Jp);
}

// The tracking error of TaskSpaceModel.error into e: position rows x - x_d, orientation
// rows log3(R R_d^T) (Rd row-major; unused without orientation rows).
void task_error(const Problem & p, const Eigen::Vector3d & pos, const Eigen::Matrix3d & R,
                const double * xd, const double * Rd_row_major, VectorXd & e) {
  for (int i : p.lin) e[i] = pos[p.rows[i]] - xd[i];
  if (!p.rot.empty()) {
    const Eigen::Matrix3d Rd = Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(Rd_row_major);
    const Eigen::Matrix3d RRdT = R * Rd.transpose();
    const Eigen::Vector3d er = pinocchio::log3(RRdT);
    for (int i : p.rot) e[i] = er[p.rows[i] - 3];
  }
}

// Plant.acceleration: ABA with tau - J^T T_dx (+ friction), tau the torque that reaches the
// joints (w.ta: the command after the actuator saturation). Uses w.Jp if fresh.
void acceleration(const Problem & p, Work & w, const Inputs & in, const VectorXd & q,
                  const VectorXd & qd, const double * d, bool jacobian_fresh, VectorXd & out) {
  Map<const VectorXd> dv(d, p.n);
  if (dv.isZero(0.0)) {  // tau - J^T 0 is tau, to the bit: no Jacobian needed
    w.tau = w.ta;
  } else {
    if (!jacobian_fresh) plant_jacobian(p, w, q);
    w.tau = w.ta;
    w.tau.noalias() -= w.Jp.transpose() * dv;
  }
  const double visc = in.settings[S_viscous], coul = in.settings[S_coulomb];
  if (visc > 0 || coul > 0) {
    const double cv = in.settings[S_coulomb_velocity];
    for (int i = 0; i < p.nv; ++i)
      w.tau[i] = w.tau[i] + (-visc * qd[i] - coul * std::tanh(qd[i] / cv));
  }
  out = pinocchio::aba(p.plant, w.dp, CRef(q), CRef(qd), CRef(w.tau));
}

// limits.apply_stops: the rigid position stops after one integration step (w.q, w.qd).
void apply_stops(const Problem & p, Work & w, const Inputs & in) {
  const JointLimitLayout & jl = in.jl;
  const int nv = p.nv;
  bool any = false;
  for (int v = 0; v < nv; ++v) {
    const double * L = in.plant_limits + static_cast<size_t>(v) * jl.width();
    w.side[v] = 0;
    const int iq = static_cast<int>(L[jl[L_q_index]]);
    if (iq < 0) continue;
    const double lo = L[jl[L_lower]], hi = L[jl[L_upper]];
    if (w.q[iq] >= hi) { w.q[iq] = hi; w.side[v] = 1; any = true; }
    else if (w.q[iq] <= lo) { w.q[iq] = lo; w.side[v] = -1; any = true; }
  }
  if (!any) return;
  bool out_any = false;
  for (int v = 0; v < nv; ++v) {
    w.outward[v] = static_cast<double>(w.side[v]) * w.qd[v] > 0;
    out_any = out_any || w.outward[v];
  }
  if (!out_any) return;
  pinocchio::computeMinverse(p.plant, w.dp, CRef(w.q));
  w.Minv = w.dp.Minv;
  w.Minv.triangularView<Eigen::StrictlyLower>() = w.Minv.transpose();
  w.qd_free = w.qd;
  while (true) {
    w.S.clear();
    for (int v = 0; v < nv; ++v)
      if (w.outward[v]) w.S.push_back(v);
    const int m = static_cast<int>(w.S.size());
    w.A_s.resize(m, m);
    w.b_s.resize(m);
    for (int a = 0; a < m; ++a) {
      w.b_s[a] = w.qd_free[w.S[a]];
      for (int c = 0; c < m; ++c) w.A_s(a, c) = w.Minv(w.S[a], w.S[c]);
    }
    w.lam_s = w.A_s.partialPivLu().solve(w.b_s);
    w.qd = w.qd_free;
    for (int a = 0; a < m; ++a) w.qd.noalias() -= w.Minv.col(w.S[a]) * w.lam_s[a];
    for (int a = 0; a < m; ++a) w.qd[w.S[a]] = 0.0;
    bool more = false;
    for (int v = 0; v < nv; ++v)
      if (!w.outward[v] && static_cast<double>(w.side[v]) * w.qd[v] > 0) {
        w.outward[v] = 1;
        more = true;
      }
    if (!more) return;
  }
}

// The controller of one run, read only: its law, one gain set (kGainFields), the settings
// vector (kSettingNames: dt, the posture task, anti-windup), the optional limits (null: none)
// and the joint limits of its own model (kJointLimitFields, the avoidance zones).
struct LawParams {
  int law;
  const double * gains;
  const double * settings;
  const double * torque_limit;       // nv
  const double * force_limit;        // n
  const double * torque_rate_limit;  // nv, N m/s
  const double * limits;             // (nv, LW)
  GainLayout gl;
  JointLimitLayout jl;
};

// What the controller carries from one tick to the next besides Work's z, e_prev and u_last
// (TaskSpaceController's _clipped, the first tick, the posture it holds).
struct LawState {
  bool first = true;
  bool clipped_prev = false;
  VectorXd q_posture;
};

// One tick of a task-space controller (TaskSpaceController.compute with the measurement and
// the reference sample given): the model terms of the estimated model at (w.q, w.qd), the
// error, the law, the force limit, the null-space posture with the joint-limit avoidance, the
// torque limit and the torque-rate limit. The one implementation of the laws: the rollout
// (run_one) and the per-tick controller (Tick) both call it. `meas` null: the measurement is
// the estimated model's own (TaskSpaceModel.measure), read from its kinematics pass.
// Writes w.u (the command), w.u_cmd (before the torque limits), w.F, w.s, w.Fhat, w.tau_null,
// w.e, w.edot, w.z, w.lam_raw, w.mu2 and w.sigma_est; st carries what the next tick needs.
void control_step(const Problem & p, Work & w, const LawParams & c, LawState & st,
                  const Measurement * measured, const double * xr, const double * xdr,
                  const double * xddr, const double * Rr) {
  const int n = p.n, nv = p.nv;
  const double * S = c.settings;
  const double dt = S[S_dt];
  const bool redundant = nv > n;
  const bool anti_windup = S[S_anti_windup] != 0;
  const GainLayout & gl = c.gl;
  const double * g = c.gains;
  Map<const VectorXd> lam(g + gl[G_lam], n), K(g + gl[G_K], n);
  Map<const VectorXd> kp(g + gl[G_kp], n), kd(g + gl[G_kd], n);
  Map<const VectorXd> windup_decay(g + gl[G_windup_decay], n);
  w.A = Map<const RowMat>(g + gl[G_A], n, n);  // row-major
  const double gamma1 = g[gl[G_gamma1]], gamma2 = g[gl[G_gamma2]], phi = g[gl[G_phi]];
  auto ctrl_limit = [&](int v, int field) {
    return c.limits[static_cast<size_t>(v) * c.jl.width() + c.jl[field]];
  };
  // controller terms on the estimated model (TaskSpaceModel.evaluate)
  pinocchio::forwardKinematics(p.est, w.de, CRef(w.q), CRef(w.qd), CRef(w.zero));
  const pinocchio::SE3 & oMf_est = pinocchio::updateFramePlacement(p.est, w.de, p.fid_est);
  Measurement own;
  if (!measured) {  // TaskSpaceModel.measure: the velocities of this pass are its own
    own.pos = oMf_est.translation();
    own.R = oMf_est.rotation();
    own.vel = pinocchio::getFrameVelocity(p.est, w.de, p.fid_est, kWorld).toVector();
  }
  const Measurement & meas = measured ? *measured : own;
  const Eigen::Matrix<double, 6, 1> acc =
      pinocchio::getFrameClassicalAcceleration(p.est, w.de, p.fid_est, kWorld).toVector();
  for (int i = 0; i < n; ++i) w.jdqd[i] = acc[p.rows[i]];
  pinocchio::computeJointJacobians(p.est, w.de);  // oMi of the pass above
  w.J6.setZero();
  pinocchio::getFrameJacobian(p.est, w.de, p.fid_est, kWorld, w.J6);
  for (int i = 0; i < n; ++i) w.J.row(i) = w.J6.row(p.rows[i]);
  pinocchio::crba(p.est, w.de, CRef(w.q));
  w.M = w.de.M;
  w.M.triangularView<Eigen::StrictlyLower>() = w.M.transpose();
  w.h = pinocchio::nonLinearEffects(p.est, w.de, CRef(w.q), CRef(w.qd));
  w.llM.compute(w.M);
  w.MinvJT = w.J.transpose();
  w.llM.solveInPlace(w.MinvJT);
  // task_inertia: exact inverse, damped below the threshold on sigma_min(J)
  w.lam_raw.noalias() = w.J * w.MinvJT;
  w.lam = 0.5 * (w.lam_raw + w.lam_raw.transpose());
  const double sigma_est = w.sigma_est = sigma_min(w.eig, w.gram, w.J);
  double & mu2 = w.mu2;
  mu2 = 0.0;
  if (sigma_est >= p.damping_threshold) {
    w.luL.compute(w.lam);
    w.D = w.luL.solve(w.eye);
  } else {
    const double ratio = sigma_est / p.damping_threshold;
    const double scale = w.lam.trace() / n;
    mu2 = p.damping * (1.0 - ratio * ratio) * scale * scale;
    w.L2.noalias() = w.lam * w.lam;
    w.L2.diagonal().array() += mu2;
    w.luL.compute(w.L2);
    w.Dd = w.luL.solve(w.lam);
    w.D = 0.5 * (w.Dd + w.Dd.transpose());
  }
  // H_x = D_x (J M^-1 h - Jdot qd)
  w.rhs.noalias() = w.MinvJT.transpose() * w.h;
  w.rhs -= w.jdqd;
  w.Hx.noalias() = w.D * w.rhs;
  const VectorXd & Hx = w.Hx;

  // error from the measurement (TaskSpaceModel.error)
  task_error(p, meas.pos, meas.R, xr, Rr, w.e);
  for (int i = 0; i < n; ++i) w.edot[i] = meas.vel[p.rows[i]] - xdr[i];
  // saturation-aware switching (TaskSpaceController.compute): the error offset z
  if (anti_windup) {
    if (st.clipped_prev && !st.first) {
      for (int i = 0; i < n; ++i) w.z[i] = w.z[i] + (w.e[i] - w.e_prev[i]);
    } else {
      for (int i = 0; i < n; ++i) w.z[i] = w.z[i] * windup_decay[i];
    }
  }
  w.e_prev = w.e;
  for (int i = 0; i < n; ++i) w.ec[i] = w.e[i] - w.z[i];

  // task force
  VectorXd & Fhat = w.Fhat;
  if (c.law == LAW_computed_torque_pd) {
    for (int i = 0; i < n; ++i) w.tmp[i] = xddr[i] - kd[i] * w.edot[i] - kp[i] * w.ec[i];
    w.F.noalias() = w.D * w.tmp;
    w.F += Hx;
    Fhat = w.F;
    w.s.setZero();
  } else {
    for (int i = 0; i < n; ++i) {
      w.s[i] = w.edot[i] + lam[i] * w.ec[i];
      w.tmp[i] = xddr[i] - lam[i] * w.edot[i];
    }
    Fhat.noalias() = w.D * w.tmp;
    Fhat += Hx;
    VectorXd & sw = w.sw;
    for (int i = 0; i < n; ++i) {
      if (c.law == LAW_sliding_sign) sw[i] = sgn(w.s[i]);
      else if (c.law == LAW_sliding_fuzzy) sw[i] = fuzzy_switch(w.s[i], gamma1, gamma2);
      else sw[i] = std::clamp(w.s[i] / phi, -1.0, 1.0);
    }
    w.y.noalias() = w.A * w.s;
    for (int i = 0; i < n; ++i) w.F[i] = (Fhat[i] - K[i] * sw[i]) - w.y[i];
  }
  if (c.force_limit)
    for (int i = 0; i < n; ++i)
      w.F[i] = std::clamp(w.F[i], -c.force_limit[i], c.force_limit[i]);
  w.u.noalias() = w.J.transpose() * w.F;
  w.tau_null.setZero();
  if (redundant) {
    const double kp = S[S_posture_kp], kd = S[S_posture_kd];
    if (p.nq == nv) {  // bit for bit the Python q - q_posture
      for (int i = 0; i < nv; ++i) w.acc0[i] = -kp * (w.q[i] - st.q_posture[i]) - kd * w.qd[i];
    } else {  // continuous joints: an angle per (cos, sin) pair (posture_error in Python)
      pinocchio::difference(p.est, st.q_posture, w.q, w.acc0);
      w.acc0 = -kp * w.acc0 - kd * w.qd;
    }
    const double gain = S[S_limit_gain];
    if (gain > 0) {  // TaskSpaceController.limit_acceleration
      w.la.setZero();
      for (int v = 0; v < nv; ++v) {
        const int iq = static_cast<int>(ctrl_limit(v, L_q_index));
        if (iq < 0) continue;
        const double rho = ctrl_limit(v, L_zone);
        const double qdv = w.qd[v];
        double d = w.q[iq] - ctrl_limit(v, L_lower);
        if (d < rho) {
          const double dd = std::max(d, 0.05 * rho);
          w.la[v] += gain * rho * (1.0 / dd - 1.0 / rho);
          if (qdv < 0) w.la[v] += qdv * qdv / (2.0 * dd);
        }
        d = ctrl_limit(v, L_upper) - w.q[iq];
        if (d < rho) {
          const double dd = std::max(d, 0.05 * rho);
          w.la[v] -= gain * rho * (1.0 / dd - 1.0 / rho);
          if (qdv > 0) w.la[v] -= qdv * qdv / (2.0 * dd);
        }
      }
      for (int i = 0; i < nv; ++i) w.acc0[i] = w.acc0[i] + w.la[i];
    }
    w.tau0.noalias() = w.M * w.acc0;
    if (S[S_posture_compensate] != 0) w.tau0 += w.h;
    w.JbarT.noalias() = w.D * w.MinvJT.transpose();
    w.y.noalias() = w.JbarT * w.tau0;
    w.tau_null = w.tau0;
    w.tau_null.noalias() -= w.J.transpose() * w.y;
    w.u += w.tau_null;
  }
  w.u_cmd = w.u;
  if (c.torque_limit)
    for (int i = 0; i < nv; ++i)
      w.u[i] = std::clamp(w.u[i], -c.torque_limit[i], c.torque_limit[i]);
  if (c.torque_rate_limit && !st.first)
    for (int i = 0; i < nv; ++i) {
      const double step = c.torque_rate_limit[i] * dt;
      w.u[i] = std::clamp(w.u[i], w.u_last[i] - step, w.u_last[i] + step);
    }
  st.clipped_prev = false;
  for (int i = 0; i < nv; ++i) st.clipped_prev = st.clipped_prev || (w.u[i] != w.u_cmd[i]);
  w.u_last = w.u;
  st.first = false;
}

void run_one(const Problem & p, const Inputs & in, int b) {
  Work w(p);
  const int n = p.n, nq = p.nq, nv = p.nv;
  const LawParams law{in.law, in.gains + static_cast<size_t>(b) * in.P, in.settings,
                      in.torque_limit, in.force_limit, in.torque_rate_limit, in.ctrl_limits,
                      in.gl, in.jl};
  const double * S = in.settings;
  const double dt = S[S_dt];
  const int substeps = static_cast<int>(S[S_substeps]);
  const bool euler = S[S_integrator] != 0;
  const int stages = euler ? 1 : 3;
  const long N = static_cast<long>(S[S_n_steps]);
  const double min_sigma = S[S_min_sigma];  // <= 0: no stop
  const double hstep = dt / substeps;
  const int delay = static_cast<int>(S[S_delay]);
  const bool ideal = S[S_ideal_plant] != 0;
  const JointLimitLayout & jl = in.jl;
  auto plant_limit = [&](int v, int field) {
    return in.plant_limits[static_cast<size_t>(v) * jl.width() + jl[field]];
  };

  w.q = Map<const VectorXd>(in.q0, nq);
  w.qd = Map<const VectorXd>(in.qd0, nv);
  LawState state;
  state.q_posture = in.posture ? VectorXd(Map<const VectorXd>(in.posture, nq)) : w.q;

  // running metrics
  const MetricLayout & ml = in.ml;
  double * met = in.metrics + static_cast<size_t>(b) * ml.width();
  std::fill(met, met + ml.width(), 0.0);
  double * m_max = met + ml[M_max_abs_error];
  double * m_after = met + ml[M_max_abs_error_after_settling];
  double * m_lin = met + ml[M_sum_error_norm_linear];
  double * m_rot = met + ml[M_sum_error_norm_angular];
  double * m_last = met + ml[M_last_tick_above_tol];  // -1: never above the tolerance
  double * m_u2 = met + ml[M_sum_u_squared];
  double * m_peak = met + ml[M_peak_abs_u];
  double * m_chat = met + ml[M_sum_u_second_difference_squared];
  double * m_mlo = met + ml[M_min_margin_lower];
  double * m_mhi = met + ml[M_min_margin_upper];
  double * m_stop = met + ml[M_ticks_at_position_limit];
  double * m_eff = met + ml[M_ticks_at_effort_limit];
  double * m_ptau = met + ml[M_peak_abs_tau];
  double * m_pstep = met + ml[M_peak_abs_tau_step];
  double * m_pqd = met + ml[M_peak_abs_qd];
  for (int i = 0; i < n; ++i) m_last[i] = -1.0;
  for (int v = 0; v < nv; ++v) m_mlo[v] = m_mhi[v] = std::numeric_limits<double>::infinity();
  VectorXd & u_prev1 = w.u_prev1;
  VectorXd & u_prev2 = w.u_prev2;

  std::vector<Measurement> ring(delay + 1);
  int64_t * st = in.status + 2 * static_cast<size_t>(b);
  st[0] = ST_ok;
  st[1] = N;
  const SeriesLayout & sl = in.sl;
  double * series_b =
      in.series ? in.series + static_cast<size_t>(b) * (N + 1) * sl.width() : nullptr;

  for (long k = 0; k <= N; ++k) {
    // the flag is set by another thread: an atomic read, every 256 ticks (a fraction of a ms)
    if ((k & 255) == 0 && __atomic_load_n(in.stop, __ATOMIC_RELAXED) != 0) {
      st[0] = ST_cancelled;
      st[1] = k;
      return;
    }
    const double t = static_cast<double>(k) * dt;
    // truth: the plant's task-space sensor (model.measure)
    pinocchio::forwardKinematics(p.plant, w.dp, CRef(w.q), CRef(w.qd));
    const pinocchio::SE3 & oMf = pinocchio::updateFramePlacement(p.plant, w.dp, p.fid_plant);
    Measurement truth;
    truth.pos = oMf.translation();
    truth.R = oMf.rotation();
    truth.vel = pinocchio::getFrameVelocity(p.plant, w.dp, p.fid_plant, kWorld).toVector();
    // J(q_k) from the placements of this pass (no second kinematics pass)
    pinocchio::computeJointJacobians(p.plant, w.dp);
    w.J6.setZero();
    pinocchio::getFrameJacobian(p.plant, w.dp, p.fid_plant, kWorld, w.J6);
    for (int i = 0; i < n; ++i) w.Jp.row(i) = w.J6.row(p.rows[i]);
    const double sigma_true = sigma_min(w.eig, w.gram, w.Jp);
    auto fail = [&](int code) {
      st[0] = code;
      st[1] = k;
      const SnapshotLayout & pl = in.pl;
      double * sn = in.snapshot + static_cast<size_t>(b) * pl.width();
      sn[pl[P_sigma_min]] = sigma_true;
      Map<VectorXd>(sn + pl[P_q], nq) = w.q;
      Map<VectorXd>(sn + pl[P_qd], nv) = w.qd;
      Map<VectorXd>(sn + pl[P_u], nv) = w.u;
      Map<VectorXd>(sn + pl[P_e], n) = w.e;
    };
    if (min_sigma > 0 && sigma_true < min_sigma) { w.u.setZero(); w.e.setZero(); fail(ST_singular); return; }
    // sensor effects: noise, then delay
    Measurement meas = truth;
    if (in.noise) {
      const double * z = in.noise + 12 * k;
      meas.pos += Map<const Eigen::Vector3d>(z);
      meas.vel += Map<const Eigen::Matrix<double, 6, 1>>(z + 3);
      if (z[9] != 0 || z[10] != 0 || z[11] != 0)
        meas.R = pinocchio::exp3(Map<const Eigen::Vector3d>(z + 9)) * truth.R;
    }
    if (delay > 0) {
      ring[k % (delay + 1)] = meas;
      meas = ring[(k < delay ? 0 : k - delay) % (delay + 1)];
    }

    control_step(p, w, law, state, &meas, in.xr + static_cast<size_t>(k) * n,
                 in.xdr + static_cast<size_t>(k) * n, in.xddr + static_cast<size_t>(k) * n,
                 p.rot.empty() ? nullptr : in.Rr + 9 * k);
    const double mu2 = w.mu2;
    const VectorXd & Fhat = w.Fhat;
    // the plant's actuators (Plant.actuate): the torque that reaches the joints
    w.ta = w.u;
    if (!ideal)
      for (int i = 0; i < nv; ++i) {
        const double lim = plant_limit(i, L_effort);
        w.ta[i] = std::clamp(w.ta[i], -lim, lim);
      }

    // _check_step
    if (!w.q.allFinite() || !w.qd.allFinite() || !w.u.allFinite() || !w.e.allFinite()) {
      fail(ST_not_finite);
      return;
    }
    if (w.qd.cwiseAbs().maxCoeff() > S[S_max_qd]) { fail(ST_joint_velocity); return; }
    if (w.e.cwiseAbs().maxCoeff() > S[S_max_error]) { fail(ST_error_bound); return; }

    // records and running metrics
    if (series_b) {
      double * r = series_b + static_cast<size_t>(k) * sl.width();
      Map<VectorXd>(r + sl[R_q], nq) = w.q;
      Map<VectorXd>(r + sl[R_qd], nv) = w.qd;
      double * x = r + sl[R_x];  // selected entries of [position, log3(rotation)]
      for (int i = 0; i < n; ++i) x[i] = p.rows[i] < 3 ? truth.pos[p.rows[i]] : 0.0;
      if (!p.rot.empty()) {
        const Eigen::Vector3d lr = pinocchio::log3(truth.R);
        for (int i : p.rot) x[i] = lr[p.rows[i] - 3];
      }
      for (int i = 0; i < n; ++i) r[sl[R_xdot] + i] = truth.vel[p.rows[i]];
      Map<VectorXd>(r + sl[R_e], n) = w.e;
      Map<VectorXd>(r + sl[R_s], n) = w.s;
      Map<VectorXd>(r + sl[R_F], n) = w.F;
      Map<VectorXd>(r + sl[R_F_hat], n) = Fhat;
      Map<VectorXd>(r + sl[R_u], nv) = w.u;
      Map<VectorXd>(r + sl[R_tau_null], nv) = w.tau_null;
      Map<VectorXd>(r + sl[R_tau], nv) = w.ta;
      Map<VectorXd>(r + sl[R_windup_offset], n) = w.z;
      r[sl[R_sigma_min]] = sigma_true;
      w.svd_l.compute(w.lam_raw);  // np.linalg.cond(J @ Minv_JT)
      const VectorXd & sv = w.svd_l.singularValues();
      r[sl[R_lambda_condition]] = sv[0] / sv[sv.size() - 1];
      r[sl[R_damping]] = mu2;
    }
    const bool after = t >= S[S_settling];
    double e_lin2 = 0.0, e_rot2 = 0.0;
    for (int i = 0; i < n; ++i) {
      const double ae = std::abs(w.e[i]);
      m_max[i] = std::max(m_max[i], ae);
      if (after) m_after[i] = std::max(m_after[i], ae);
      if (ae > S[S_conv_tol]) m_last[i] = static_cast<double>(k);
    }
    for (int i : p.lin) e_lin2 += w.e[i] * w.e[i];
    for (int i : p.rot) e_rot2 += w.e[i] * w.e[i];
    m_lin[0] += std::sqrt(e_lin2);
    m_rot[0] += std::sqrt(e_rot2);
    for (int i = 0; i < nv; ++i) {
      m_u2[i] += w.u[i] * w.u[i];
      m_peak[i] = std::max(m_peak[i], std::abs(w.u[i]));
      if (k >= 2) {
        const double d2 = w.u[i] - 2 * u_prev1[i] + u_prev2[i];
        m_chat[i] += d2 * d2;
      }
    }
    u_prev2 = u_prev1;
    u_prev1 = w.u;
    for (int v = 0; v < nv; ++v) {  // limits: measured against the plant's, ideal or not
      const double at = std::abs(w.ta[v]);
      m_ptau[v] = std::max(m_ptau[v], at);
      if (at >= plant_limit(v, L_effort)) m_eff[v] += 1.0;
      if (k >= 1) m_pstep[v] = std::max(m_pstep[v], std::abs(w.ta[v] - w.ta_prev[v]));
      m_pqd[v] = std::max(m_pqd[v], std::abs(w.qd[v]));
      const int iq = static_cast<int>(plant_limit(v, L_q_index));
      if (iq < 0) continue;
      const double lo = plant_limit(v, L_lower), hi = plant_limit(v, L_upper);
      m_mlo[v] = std::min(m_mlo[v], w.q[iq] - lo);
      m_mhi[v] = std::min(m_mhi[v], hi - w.q[iq]);
      if (w.q[iq] <= lo || w.q[iq] >= hi) m_stop[v] += 1.0;
    }
    w.ta_prev = w.ta;
    if (k == N) break;

    // plant: Plant.step, substeps times, torque held
    for (int sub = 0; sub < substeps; ++sub) {
      const double * d = in.dist + (static_cast<size_t>(k) * substeps + sub) * stages * n;
      const double hh = hstep;
      const bool fresh = sub == 0;  // w.Jp holds J(q_k) from the sensor step
      if (euler) {
        acceleration(p, w, in, w.q, w.qd, d, fresh, w.a1);
        w.qdn = w.qd + hh * w.a1;
        w.dq = w.qdn * hh;
        pinocchio::integrate(p.plant, w.q, w.dq, w.qn);
      } else {
        acceleration(p, w, in, w.q, w.qd, d, fresh, w.a1);
        w.v2 = w.qd + 0.5 * hh * w.a1;
        w.dq = 0.5 * hh * w.qd;
        pinocchio::integrate(p.plant, w.q, w.dq, w.q2);
        acceleration(p, w, in, w.q2, w.v2, d + n, false, w.a2);
        w.v3 = w.qd + 0.5 * hh * w.a2;
        w.dq = 0.5 * hh * w.v2;
        pinocchio::integrate(p.plant, w.q, w.dq, w.q3);
        acceleration(p, w, in, w.q3, w.v3, d + n, false, w.a3);
        w.v4 = w.qd + hh * w.a3;
        w.dq = hh * w.v3;
        pinocchio::integrate(p.plant, w.q, w.dq, w.q4);
        acceleration(p, w, in, w.q4, w.v4, d + 2 * n, false, w.a4);
        w.dq = hh / 6.0 * (w.qd + 2 * w.v2 + 2 * w.v3 + w.v4);
        pinocchio::integrate(p.plant, w.q, w.dq, w.qn);
        w.qdn = w.qd + hh / 6.0 * (w.a1 + 2 * w.a2 + 2 * w.a3 + w.a4);
      }
      w.q = w.qn;
      w.qd = w.qdn;
      if (!ideal) apply_stops(p, w, in);
    }
  }
}

template <typename T, typename A>
const T * opt_ptr(const A & a) {
  return a.size() == 0 ? nullptr : a.data();
}

void run(const Problem & p, int law, In2 gains, In1 settings, In1 q0, In1 qd0, In2 xr,
         In2 xdr, In2 xddr, In2 Rr, In2 dist, In1 torque_limit, In1 force_limit, In1 posture,
         In2 noise, In2 plant_limits, In2 controller_limits, In1 torque_rate_limit,
         Out3 series, Out2 metrics, OutI2 status, Out2 snapshot, int threads, InI1 stop) {
  if (settings.shape(0) != S_COUNT) throw std::invalid_argument("settings has the wrong length");
  if (law < 0 || law >= LAW_COUNT) throw std::invalid_argument("unknown control law");
  const GainLayout gl(kGainFields, p.nq, p.nv, p.n);
  const SeriesLayout sl(kSeriesFields, p.nq, p.nv, p.n);
  const MetricLayout ml(kMetricFields, p.nq, p.nv, p.n);
  const SnapshotLayout pl(kSnapshotFields, p.nq, p.nv, p.n);
  const JointLimitLayout jl(kJointLimitFields, p.nq, p.nv, p.n);
  const long N = static_cast<long>(settings(S_n_steps));
  const int substeps = static_cast<int>(settings(S_substeps));
  const int stages = settings(S_integrator) != 0 ? 1 : 3;
  const size_t B = gains.shape(0);
  auto need = [](bool ok, const char * what) {
    if (!ok) throw std::invalid_argument(std::string("kernel input has the wrong shape: ") + what);
  };
  need(gains.shape(1) == static_cast<size_t>(gl.width()), "gains");
  need(q0.shape(0) == static_cast<size_t>(p.nq) && qd0.shape(0) == static_cast<size_t>(p.nv), "q0/qd0");
  for (const In2 * a : {&xr, &xdr, &xddr})
    need(a->shape(0) == static_cast<size_t>(N + 1) && a->shape(1) == static_cast<size_t>(p.n), "reference");
  need(p.rot.empty() || (Rr.shape(0) == static_cast<size_t>(N + 1) && Rr.shape(1) == 9), "rotation");
  need(dist.shape(0) == static_cast<size_t>(N * substeps * stages) && dist.shape(1) == static_cast<size_t>(p.n), "disturbance");
  need(torque_limit.shape(0) == 0 || torque_limit.shape(0) == static_cast<size_t>(p.nv), "torque_limit");
  need(force_limit.shape(0) == 0 || force_limit.shape(0) == static_cast<size_t>(p.n), "force_limit");
  need(posture.shape(0) == 0 || posture.shape(0) == static_cast<size_t>(p.nq), "posture");
  need(noise.shape(0) == 0 || (noise.shape(0) == static_cast<size_t>(N + 1) && noise.shape(1) == 12), "noise");
  for (const In2 * a : {&plant_limits, &controller_limits})
    need(a->shape(0) == static_cast<size_t>(p.nv) && a->shape(1) == static_cast<size_t>(jl.width()), "joint limits");
  need(torque_rate_limit.shape(0) == 0 || torque_rate_limit.shape(0) == static_cast<size_t>(p.nv), "torque_rate_limit");
  const int W = sl.width();
  const bool keep = series.shape(0) != 0;
  need(!keep || (series.shape(0) == B && series.shape(1) == static_cast<size_t>(N + 1) &&
                 series.shape(2) == static_cast<size_t>(W)), "series");
  need(metrics.shape(0) == B && metrics.shape(1) == static_cast<size_t>(ml.width()), "metrics");
  need(status.shape(0) == B && status.shape(1) == 2, "status");
  need(snapshot.shape(0) == B && snapshot.shape(1) == static_cast<size_t>(pl.width()),
       "snapshot");
  need(stop.shape(0) == 1, "stop");

  Inputs in{law, gains.data(), static_cast<int>(gains.shape(1)), settings.data(), q0.data(),
            qd0.data(), xr.data(), xdr.data(), xddr.data(),
            p.rot.empty() ? nullptr : Rr.data(), dist.data(),
            opt_ptr<double>(torque_limit), opt_ptr<double>(force_limit),
            opt_ptr<double>(posture), opt_ptr<double>(noise), plant_limits.data(),
            controller_limits.data(), opt_ptr<double>(torque_rate_limit),
            keep ? series.data() : nullptr, metrics.data(), status.data(), snapshot.data(),
            stop.data(), gl, sl, ml, pl, jl};
  const int T = std::max(1, std::min<int>(threads, static_cast<int>(B)));
  nb::gil_scoped_release release;
  std::atomic<size_t> next{0};
  std::vector<std::string> errors(T);
  auto worker = [&](int id) {
    try {
      for (size_t b = next++; b < B; b = next++) run_one(p, in, static_cast<int>(b));
    } catch (const std::exception & ex) {
      errors[id] = ex.what();
      next = B;
    }
  };
  if (T == 1) {
    worker(0);
  } else {
    std::vector<std::thread> pool;
    for (int i = 0; i < T; ++i) pool.emplace_back(worker, i);
    for (auto & th : pool) th.join();
  }
  for (const auto & e : errors)
    if (!e.empty()) throw std::runtime_error("kernel rollout failed: " + e);
}

// -- the per-tick controller -------------------------------------------------------------------

// The built-in references of references.py, sampled here with the formulas and the order of
// operations of their Python sample(): a Circle or a PointToPoint, optionally inside a
// PoseReference (constant rotation). Any other reference is sampled in Python and handed in.
#define TF_REFERENCES(X) X(sampled) X(circle) X(point_to_point)
enum ReferenceKind {
#define TF_ENUM(name) REF_##name,
  TF_REFERENCES(TF_ENUM)
#undef TF_ENUM
  REF_COUNT
};
const char * const kReferenceNames[] = {
#define TF_NAME(name) #name,
    TF_REFERENCES(TF_NAME)
#undef TF_NAME
};

struct BuiltinReference {
  int kind = REF_sampled;
  std::vector<double> a, b;  // circle: its centre; point to point: start, goal
  double radius = 0, period = 1, phase = 0, ramp = 0, duration = 1, t0 = 0;
  int plane_i = 0, plane_j = -1;
  std::vector<int> lin_index;  // the task's position rows, taken from the position sample
  std::vector<double> rot_x;   // PoseReference: the entries of log3(R_d) of the rotation rows
  std::vector<double> R;       // PoseReference: R_d, row-major (empty: none)
  std::vector<double> px, pv, pa;  // the position sample

  // x_d, xdot_d, xddot_d of the task at t (n entries each)
  void sample(double t, double * x, double * xd, double * xdd) {
    const size_t dim = a.size();
    px.assign(dim, 0.0);
    pv.assign(dim, 0.0);
    pa.assign(dim, 0.0);
    if (kind == REF_circle) {
      const double w = 2 * M_PI / period, T = ramp;
      double an, ad, add;
      if (T <= 0) {
        an = phase + w * t; ad = w; add = 0.0;
      } else if (t < T) {
        const double tau = std::max(t, 0.0) / T;
        an = phase + w * (T * (2.5 * std::pow(tau, 4.0) - 3 * std::pow(tau, 5.0) +
                               std::pow(tau, 6.0)));
        ad = w * (10 * std::pow(tau, 3.0) - 15 * std::pow(tau, 4.0) + 6 * std::pow(tau, 5.0));
        add = w * ((30 * std::pow(tau, 2.0) - 60 * std::pow(tau, 3.0) +
                    30 * std::pow(tau, 4.0)) / T);
      } else {
        an = phase + w * (t - 0.5 * T); ad = w; add = 0.0;
      }
      const double c = std::cos(an), s = std::sin(an), r = radius;
      px = a;
      px[plane_i] += r * c;
      pv[plane_i] = -r * ad * s;
      pa[plane_i] = -r * add * s - r * std::pow(ad, 2.0) * c;
      if (plane_j >= 0) {
        px[plane_j] += r * s;
        pv[plane_j] = r * ad * c;
        pa[plane_j] = r * add * c - r * std::pow(ad, 2.0) * s;
      }
    } else {  // point to point
      const double T = duration;
      const double tau = std::min(std::max((t - t0) / T, 0.0), 1.0);
      const double pp = 10 * std::pow(tau, 3.0) - 15 * std::pow(tau, 4.0) +
                        6 * std::pow(tau, 5.0);
      const double dp = (30 * std::pow(tau, 2.0) - 60 * std::pow(tau, 3.0) +
                         30 * std::pow(tau, 4.0)) / T;
      const double ddp = (60 * tau - 180 * std::pow(tau, 2.0) + 120 * std::pow(tau, 3.0)) /
                         std::pow(T, 2.0);
      for (size_t i = 0; i < dim; ++i) {
        const double d = b[i] - a[i];
        px[i] = a[i] + pp * d;
        pv[i] = dp * d;
        pa[i] = ddp * d;
      }
    }
    size_t k = 0;
    for (int i : lin_index) { x[k] = px[i]; xd[k] = pv[i]; xdd[k] = pa[i]; ++k; }
    for (double v : rot_x) { x[k] = v; xd[k] = 0.0; xdd[k] = 0.0; ++k; }
  }
};

std::string repr(const double * v, int count) {
  std::ostringstream out;
  out.precision(17);
  out << "[";
  for (int i = 0; i < count; ++i) out << (i ? ", " : "") << v[i];
  out << "]";
  return out.str();
}

[[noreturn]] void raise_error(const nb::object & type, const std::string & message) {
  PyErr_SetString(type.ptr(), message.c_str());
  throw nb::python_error();
}

using Vec = std::vector<double>;
using OutArray = nb::ndarray<nb::numpy, double, nb::ndim<1>>;

OutArray to_numpy(const double * v, size_t count) {
  double * data = new double[count];
  std::copy(v, v + count, data);
  nb::capsule owner(data, [](void * d) noexcept { delete[] static_cast<double *>(d); });
  return OutArray(data, {count}, owner);
}

// A 1-D float64 buffer (a numpy array) read in place: nanobind's ndarray import costs about
// 0.6 us per argument, a third of what the tick adds to the model terms. Anything else raises
// TypeError before the tick changes any state; ControlLoop then converts and calls again.
class Buffer {
 public:
  Buffer(nb::handle h, bool writable) {
    const int flags = PyBUF_STRIDES | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(h.ptr(), &view_, flags) != 0) {
      PyErr_Clear();
      throw nb::type_error("expected a 1-D float64 array");
    }
    if (view_.ndim != 1 || view_.itemsize != 8 || !view_.format ||
        std::string(view_.format) != "d" || (writable && view_.strides[0] != 8)) {
      PyBuffer_Release(&view_);
      throw nb::type_error("expected a 1-D float64 array");
    }
  }
  ~Buffer() { PyBuffer_Release(&view_); }
  Buffer(const Buffer &) = delete;
  Buffer & operator=(const Buffer &) = delete;
  size_t size() const { return static_cast<size_t>(view_.shape[0]); }
  double operator[](size_t i) const {
    return *reinterpret_cast<const double *>(static_cast<const char *>(view_.buf) +
                                             static_cast<Py_ssize_t>(i) * view_.strides[0]);
  }
  double * data() { return static_cast<double *>(view_.buf); }

 private:
  Py_buffer view_{};
};

// ControlLoop's compiled engine (control_loop.py): one call per tick does the checks of the
// Python loop (shapes, finiteness, the tick timing), samples a built-in reference, runs
// control_step (the rollout's law) and applies the loop's torque-rate limit and clamp. It
// owns its copy of the model, the gains and the limits; reset() starts a new run.
class Tick {
 public:
  Tick(const Problem & problem, int law, In1 gains, In1 settings, In1 torque_limit,
       In1 force_limit, In1 torque_rate_limit, In1 posture, In2 limits, In1 loop_torque_limit,
       In1 loop_rate_limit, double dt, double max_gap_periods, nb::object input_error,
       nb::object timing_error, nb::object result_error)
      : p_(problem), w_(p_), gl_(kGainFields, p_.nq, p_.nv, p_.n),
        jl_(kJointLimitFields, p_.nq, p_.nv, p_.n), law_(law), dt_(dt),
        max_gap_(max_gap_periods), input_error_(std::move(input_error)),
        timing_error_(std::move(timing_error)), result_error_(std::move(result_error)) {
    auto copy = [](const In1 & a) { return Vec(a.data(), a.data() + a.shape(0)); };
    auto need = [](bool ok, const char * what) {
      if (!ok) throw std::invalid_argument(std::string("Tick input has the wrong shape: ") + what);
    };
    const size_t nq = p_.nq, nv = p_.nv, n = p_.n;
    need(law >= 0 && law < LAW_COUNT, "law");
    need(gains.shape(0) == static_cast<size_t>(gl_.width()), "gains");
    need(settings.shape(0) == S_COUNT, "settings");
    need(torque_limit.shape(0) == 0 || torque_limit.shape(0) == nv, "torque_limit");
    need(force_limit.shape(0) == 0 || force_limit.shape(0) == n, "force_limit");
    need(torque_rate_limit.shape(0) == 0 || torque_rate_limit.shape(0) == nv, "torque_rate_limit");
    need(posture.shape(0) == 0 || posture.shape(0) == nq, "posture");
    need(limits.shape(0) == nv && limits.shape(1) == static_cast<size_t>(jl_.width()), "limits");
    need(loop_torque_limit.shape(0) == 0 || loop_torque_limit.shape(0) == nv, "loop torque limit");
    need(loop_rate_limit.shape(0) == 0 || loop_rate_limit.shape(0) == nv, "loop rate limit");
    gains_ = copy(gains);
    settings_ = copy(settings);
    torque_limit_ = copy(torque_limit);
    force_limit_ = copy(force_limit);
    torque_rate_limit_ = copy(torque_rate_limit);
    posture_ = copy(posture);
    limits_ = Vec(limits.data(), limits.data() + limits.shape(0) * limits.shape(1));
    loop_torque_limit_ = copy(loop_torque_limit);
    loop_rate_limit_ = copy(loop_rate_limit);
    x_.assign(n, 0.0); xd_.assign(n, 0.0); xdd_.assign(n, 0.0);
    w_.u_loop.setZero(nv);
    u_loop_last_.setZero(nv);
    reset();
  }

  void reset() {
    state_ = LawState();
    if (!posture_.empty()) state_.q_posture = Map<const VectorXd>(posture_.data(), p_.nq);
    w_.z.setZero();
    w_.e_prev.setZero();
    w_.u_last.setZero();
    has_last_ = false;
    t_last_ = 0.0;
    measured_ = false;
    sampled_ = false;
  }

  void set_circle(In1 center, double radius, double period, double phase, double ramp,
                  std::vector<int> plane) {
    ref_ = BuiltinReference();
    ref_.kind = REF_circle;
    ref_.a.assign(center.data(), center.data() + center.shape(0));
    ref_.radius = radius; ref_.period = period; ref_.phase = phase; ref_.ramp = ramp;
    ref_.plane_i = plane.at(0);
    ref_.plane_j = plane.size() > 1 ? plane[1] : -1;
    identity_rows();
  }

  void set_point_to_point(In1 start, In1 goal, double duration, double t0) {
    ref_ = BuiltinReference();
    ref_.kind = REF_point_to_point;
    ref_.a.assign(start.data(), start.data() + start.shape(0));
    ref_.b.assign(goal.data(), goal.data() + goal.shape(0));
    need_same(ref_.a.size() == ref_.b.size(), "start and goal differ in length");
    ref_.duration = duration; ref_.t0 = t0;
    identity_rows();
  }

  // PoseReference around the position reference set last: the task's position rows from
  // it, then the constant rotation rows.
  void set_pose(std::vector<int> lin_index, std::vector<double> rot_x, In1 rotation) {
    need_same(ref_.kind != REF_sampled, "set a position reference before the pose");
    need_same(rotation.shape(0) == 9, "the rotation has 9 entries (row-major)");
    for (int i : lin_index)
      need_same(i >= 0 && static_cast<size_t>(i) < ref_.a.size(), "row out of range");
    ref_.lin_index = std::move(lin_index);
    ref_.rot_x = std::move(rot_x);
    ref_.R.assign(rotation.data(), rotation.data() + 9);
    need_same(reference_fits(), "the pose reference's size differs from the task's");
  }

  // The reference of the next step, sampled by the caller (references without a built-in).
  void set_sample(In1 x, In1 xd, In1 xdd, In1 rotation) {
    const size_t n = p_.n;
    need_same(x.shape(0) == n && xd.shape(0) == n && xdd.shape(0) == n, "sample size");
    need_same(rotation.shape(0) == 0 || rotation.shape(0) == 9, "rotation size");
    std::copy(x.data(), x.data() + n, x_.begin());
    std::copy(xd.data(), xd.data() + n, xd_.begin());
    std::copy(xdd.data(), xdd.data() + n, xdd_.begin());
    sample_R_.assign(rotation.data(), rotation.data() + rotation.shape(0));
    sampled_ = true;
  }

  // The sensed end-effector of the next step (else the model's own, from q and qd).
  void set_measurement(In1 position, In1 rotation, In1 velocity) {
    need_same(position.shape(0) == 3 && rotation.shape(0) == 9 && velocity.shape(0) == 6,
              "measurement sizes 3, 9 (row-major), 6");
    meas_.pos = Map<const Eigen::Vector3d>(position.data());
    meas_.R = Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(rotation.data());
    meas_.vel = Map<const Eigen::Matrix<double, 6, 1>>(velocity.data());
    measured_ = true;
  }

  // One tick: the joint torque for (q, qd) at time t, after every limit, written to `out`
  // (nv float64, contiguous).
  void step(nb::handle q_in, nb::handle qd_in, double t, nb::handle out_in) {
    const int nq = p_.nq, nv = p_.nv, n = p_.n;
    const Buffer q(q_in, false), qd(qd_in, false);
    Buffer out(out_in, true);
    if (out.size() != static_cast<size_t>(nv))
      throw std::invalid_argument("Tick.step: out must have nv entries");
    const bool measured = measured_, sampled = sampled_;
    measured_ = sampled_ = false;  // both hold for this step only, even one that raises
    check_vector("q", q, nq, w_.q);
    check_vector("qd", qd, nv, w_.qd);
    check_time(t);
    const double * Rr = nullptr;
    if (sampled) {
      Rr = sample_R_.empty() ? nullptr : sample_R_.data();
    } else if (ref_.kind != REF_sampled) {
      if (!reference_fits())
        throw std::invalid_argument("Tick.step: the reference's size differs from the task's");
      ref_.sample(t, x_.data(), xd_.data(), xdd_.data());
      Rr = ref_.R.empty() ? nullptr : ref_.R.data();
    } else {
      throw std::logic_error("Tick.step: no reference (set one, or set_sample each step)");
    }
    if (!p_.rot.empty() && !Rr)
      raise_error(input_error_, "task axes include orientation, so the reference must give a "
                          "rotation (use PoseReference)");
    if (!has_last_ && posture_.empty()) state_.q_posture = w_.q;  // captured at the first tick
    const LawParams c{law_, gains_.data(), settings_.data(), ptr(torque_limit_),
                      ptr(force_limit_), ptr(torque_rate_limit_), limits_.data(), gl_, jl_};
    control_step(p_, w_, c, state_, measured ? &meas_ : nullptr, x_.data(), xd_.data(),
                 xdd_.data(), Rr);
    if (!w_.u.allFinite() || !w_.F.allFinite())
      raise_error(result_error_, "the compiled controller computed a non-finite command (u = " +
                               repr(w_.u.data(), nv) + ", F = " + repr(w_.F.data(), n) +
                               ") from finite inputs: the gains or the errors are too large "
                               "for floating point");
    VectorXd & u = w_.u_loop;
    u = w_.u;
    if (!loop_rate_limit_.empty() && has_last_) {
      const double elapsed = t - t_last_;
      for (int i = 0; i < nv; ++i) {
        const double s = loop_rate_limit_[i] * elapsed;
        u[i] = std::clamp(u[i], u_loop_last_[i] - s, u_loop_last_[i] + s);
      }
    }
    if (!loop_torque_limit_.empty())
      for (int i = 0; i < nv; ++i)
        u[i] = std::clamp(u[i], -loop_torque_limit_[i], loop_torque_limit_[i]);
    if (!u.allFinite())
      raise_error(input_error_, "the controller returned a non-finite torque " + repr(u.data(), nv) +
                              "; the state is outside what its model can handle");
    t_last_ = t;
    has_last_ = true;
    u_loop_last_ = u;
    std::copy(u.data(), u.data() + nv, out.data());
  }

  // The last tick's ControlCommand fields (u after the loop's limits).
  nb::dict command() const {
    if (!has_last_) throw std::logic_error("Tick.command: no tick since the last reset");
    nb::dict d;
    const int n = p_.n, nv = p_.nv;
    d["u"] = to_numpy(w_.u_loop.data(), nv);
    d["F"] = to_numpy(w_.F.data(), n);
    d["s"] = to_numpy(w_.s.data(), n);
    d["e"] = to_numpy(w_.e.data(), n);
    d["edot"] = to_numpy(w_.edot.data(), n);
    d["F_hat"] = to_numpy(w_.Fhat.data(), n);
    d["tau_null"] = to_numpy(w_.tau_null.data(), nv);
    d["windup_offset"] = to_numpy(w_.z.data(), n);
    d["sigma_min"] = w_.sigma_est;
    d["damping"] = w_.mu2;
    d["clipped"] = state_.clipped_prev;
    return d;
  }

  int reference_kind() const { return ref_.kind; }

 private:
  static const double * ptr(const Vec & v) { return v.empty() ? nullptr : v.data(); }

  static void need_same(bool ok, const char * what) {
    if (!ok) throw std::invalid_argument(std::string("Tick: ") + what);
  }

  // A position reference alone gives the task vector as it is (a PoseReference's set_pose
  // then picks its rows): its size is checked when the step samples it.
  void identity_rows() {
    ref_.lin_index.resize(ref_.a.size());
    for (size_t i = 0; i < ref_.a.size(); ++i) ref_.lin_index[i] = static_cast<int>(i);
  }

  bool reference_fits() const {
    return ref_.lin_index.size() + ref_.rot_x.size() == static_cast<size_t>(p_.n);
  }

  void check_vector(const char * name, const Buffer & a, int size, VectorXd & out) {
    if (a.size() != static_cast<size_t>(size))
      raise_error(input_error_, std::string(name) + " must have shape (" + std::to_string(size) +
                              ",), got (" + std::to_string(a.size()) + ",)");
    for (int i = 0; i < size; ++i) out[i] = a[i];
    if (!out.allFinite())
      raise_error(input_error_, std::string(name) + " must be finite, got " + repr(out.data(), size));
  }

  void check_time(double t) {
    if (std::isfinite(t) && (!has_last_ || (t > t_last_ && t - t_last_ <= max_gap_ * dt_)))
      return;  // the usual tick: no message to build
    std::ostringstream m;
    m.precision(17);
    if (!std::isfinite(t)) {
      m << "t must be finite, got " << t;
      raise_error(input_error_, m.str());
    }
    if (t < t_last_) {
      m << "t went backwards: " << t << " s after " << t_last_
        << " s; call reset() to start a new run";
      raise_error(timing_error_, m.str());
    }
    if (t == t_last_) {
      m << "t = " << t << " s repeats the previous tick: a stale state";
      raise_error(timing_error_, m.str());
    }
    m << "t jumped by " << t - t_last_ << " s, more than max_gap_periods = " << max_gap_
      << " periods of " << dt_ << " s; call reset() to start a new run";
    raise_error(timing_error_, m.str());
  }

  Problem p_;
  Work w_;
  GainLayout gl_;
  JointLimitLayout jl_;
  int law_;
  double dt_, max_gap_;
  nb::object input_error_, timing_error_, result_error_;
  Vec gains_, settings_, torque_limit_, force_limit_, torque_rate_limit_, posture_, limits_,
      loop_torque_limit_, loop_rate_limit_;
  LawState state_;
  BuiltinReference ref_;
  Vec x_, xd_, xdd_, sample_R_;
  Measurement meas_;
  bool measured_ = false, sampled_ = false, has_last_ = false;
  double t_last_ = 0.0;
  VectorXd u_loop_last_;
};

// The floor: the Pinocchio calls one closed-loop step needs, alone, in a C++ loop.
// 4 ABA of the plant (RK4 stages), then the estimated model's kinematics with Jdot qd,
// joint Jacobians, CRBA and nonlinear effects. With `full`, also what this formulation needs
// besides: the plant's kinematics with velocity (the task-space sensor) and its frame
// Jacobian at each RK4 stage (u - J^T T_dx). Returns microseconds per step.
double floor_impl(const Problem & p, In1 q, In1 qd, In1 tau, long iterations, bool full) {
  Data dp(p.plant), de(p.est);
  const VectorXd qv = Map<const VectorXd>(q.data(), p.nq);
  const VectorXd vv = Map<const VectorXd>(qd.data(), p.nv);
  const VectorXd tv = Map<const VectorXd>(tau.data(), p.nv);
  const VectorXd zero = VectorXd::Zero(p.nv);
  Matrix6x J6 = Matrix6x::Zero(6, p.nv);
  double sink = 0.0;
  nb::gil_scoped_release release;
  const auto start = std::chrono::steady_clock::now();
  for (long i = 0; i < iterations; ++i) {
    if (full) {
      pinocchio::forwardKinematics(p.plant, dp, CRef(qv), CRef(vv));
      pinocchio::updateFramePlacement(p.plant, dp, p.fid_plant);
      sink += pinocchio::getFrameVelocity(p.plant, dp, p.fid_plant, kWorld).linear()[0];
      pinocchio::computeJointJacobians(p.plant, dp);
      pinocchio::getFrameJacobian(p.plant, dp, p.fid_plant, kWorld, J6);
    }
    for (int stage = 0; stage < 4; ++stage) {
      if (full && stage > 0)
        pinocchio::computeFrameJacobian(p.plant, dp, qv, p.fid_plant, kWorld, J6);
      sink += J6(0, 0) + pinocchio::aba(p.plant, dp, CRef(qv), CRef(vv), CRef(tv))[0];
    }
    pinocchio::forwardKinematics(p.est, de, CRef(qv), CRef(vv), CRef(zero));
    pinocchio::updateFramePlacement(p.est, de, p.fid_est);
    sink += pinocchio::getFrameClassicalAcceleration(p.est, de, p.fid_est, kWorld).linear()[0];
    pinocchio::computeJointJacobians(p.est, de);
    pinocchio::getFrameJacobian(p.est, de, p.fid_est, kWorld, J6);
    sink += pinocchio::crba(p.est, de, CRef(qv))(0, 0);
    sink += pinocchio::nonLinearEffects(p.est, de, CRef(qv), CRef(vv))[0];
  }
  const double us = std::chrono::duration<double, std::micro>(
                        std::chrono::steady_clock::now() - start).count();
  if (sink == 42.4242) return -1.0;  // keeps the loop from being optimised away
  return us / static_cast<double>(iterations);
}

double floor_us(const Problem & p, In1 q, In1 qd, In1 tau, long iterations) {
  return floor_impl(p, q, qd, tau, iterations, false);
}

double floor_full_us(const Problem & p, In1 q, In1 qd, In1 tau, long iterations) {
  return floor_impl(p, q, qd, tau, iterations, true);
}

// One ABA of the plant in C++, for the floor table and a sanity check of the model transfer.
std::vector<double> aba_plant(const Problem & p, In1 q, In1 qd, In1 tau) {
  Data d(p.plant);
  const VectorXd qv = Map<const VectorXd>(q.data(), p.nq);
  const VectorXd vv = Map<const VectorXd>(qd.data(), p.nv);
  const VectorXd tv = Map<const VectorXd>(tau.data(), p.nv);
  const VectorXd a = pinocchio::aba(p.plant, d, CRef(qv), CRef(vv), CRef(tv));
  return std::vector<double>(a.data(), a.data() + a.size());
}

// The true model's terms of the stability conditions (eqs 32-33) at recorded states: what
// taskspace_fsmc/stability.py's stability_trace evaluates per sample with TaskSpaceModel's
// evaluate() and task_inertia_time_derivative(), the same calls in the same order, for all
// samples in one call. Per sample k (rows of q, qd, u): D_x (n x n, damped below
// `threshold` on sigma_min(J) with `damping` as TaskSpaceModel.task_inertia does), H_x,
// F_true = D_x (M^-1 J^T)^T u and dD_x/dt = -D_x d(J M^-1 J^T)/dt D_x, symmetrised.
void stability_terms(const Problem & p, In2 q, In2 qd, In2 u, double threshold, double damping,
                     Out3 Dx, Out2 Hx, Out2 Ftrue, Out3 dDx) {
  const size_t N = q.shape(0);
  const int n = p.n, nv = p.nv, nq = p.nq;
  if (q.shape(1) != static_cast<size_t>(nq) || qd.shape(0) != N || u.shape(0) != N ||
      qd.shape(1) != static_cast<size_t>(nv) || u.shape(1) != static_cast<size_t>(nv) ||
      Dx.shape(0) != N || Hx.shape(0) != N || Ftrue.shape(0) != N || dDx.shape(0) != N ||
      Dx.shape(1) != static_cast<size_t>(n) || Dx.shape(2) != static_cast<size_t>(n) ||
      dDx.shape(1) != static_cast<size_t>(n) || dDx.shape(2) != static_cast<size_t>(n) ||
      Hx.shape(1) != static_cast<size_t>(n) || Ftrue.shape(1) != static_cast<size_t>(n))
    throw std::invalid_argument("stability_terms: array shapes do not match the problem");
  Data d(p.plant);
  Matrix6x J6 = Matrix6x::Zero(6, nv), dJ6 = Matrix6x::Zero(6, nv);
  MatrixXd J(n, nv), Jdot(n, nv), M(nv, nv), X(nv, n), lam(n, n), D(n, n), L2(n, n),
      gram(n, n), Mdot(nv, nv), lam_dot(n, n), dD(n, n);
  const MatrixXd eye = MatrixXd::Identity(n, n);
  VectorXd qk(nq), vk(nv), uk(nv), h(nv), jdqd(n), zero = VectorXd::Zero(nv);
  Eigen::SelfAdjointEigenSolver<MatrixXd> eig(n);
  Eigen::LLT<MatrixXd> llM;
  Eigen::PartialPivLU<MatrixXd> luL;
  nb::gil_scoped_release release;
  for (size_t k = 0; k < N; ++k) {
    qk = Map<const VectorXd>(q.data() + k * nq, nq);
    vk = Map<const VectorXd>(qd.data() + k * nv, nv);
    uk = Map<const VectorXd>(u.data() + k * nv, nv);
    // evaluate(): kinematics with qdd = 0 (Jdot qd), the Jacobian, M, h
    pinocchio::forwardKinematics(p.plant, d, CRef(qk), CRef(vk), CRef(zero));
    pinocchio::updateFramePlacement(p.plant, d, p.fid_plant);
    const auto acc =
        pinocchio::getFrameClassicalAcceleration(p.plant, d, p.fid_plant, kWorld).toVector();
    for (int i = 0; i < n; ++i) jdqd[i] = acc[p.rows[i]];
    pinocchio::computeJointJacobians(p.plant, d);
    J6.setZero();
    pinocchio::getFrameJacobian(p.plant, d, p.fid_plant, kWorld, J6);
    for (int i = 0; i < n; ++i) J.row(i) = J6.row(p.rows[i]);
    pinocchio::crba(p.plant, d, CRef(qk));
    M = d.M;
    M.triangularView<Eigen::StrictlyLower>() = M.transpose();
    h = pinocchio::nonLinearEffects(p.plant, d, CRef(qk), CRef(vk));
    llM.compute(M);
    X = J.transpose();
    llM.solveInPlace(X);  // M^-1 J^T
    lam.noalias() = J * X;
    lam = 0.5 * (lam + lam.transpose()).eval();
    if (sigma_min(eig, gram, J) >= threshold) {
      luL.compute(lam);
      D = luL.solve(eye);
    } else {
      const double ratio = sigma_min(eig, gram, J) / threshold;
      const double scale = lam.trace() / n;
      L2.noalias() = lam * lam;
      L2.diagonal().array() += damping * (1.0 - ratio * ratio) * scale * scale;
      luL.compute(L2);
      D = luL.solve(lam);
      D = 0.5 * (D + D.transpose()).eval();
    }
    Map<RowMat>(Dx.data() + k * n * n, n, n) = D;
    Map<VectorXd>(Hx.data() + k * n, n) = D * (X.transpose() * h - jdqd);
    Map<VectorXd>(Ftrue.data() + k * n, n) = D * (X.transpose() * uk);
    // task_inertia_time_derivative(): Jdot from the Jacobians' time variation, Mdot = C + C^T
    pinocchio::computeJointJacobiansTimeVariation(p.plant, d, CRef(qk), CRef(vk));
    dJ6.setZero();
    pinocchio::getFrameJacobianTimeVariation(p.plant, d, p.fid_plant, kWorld, dJ6);
    for (int i = 0; i < n; ++i) Jdot.row(i) = dJ6.row(p.rows[i]);
    Mdot = pinocchio::computeCoriolisMatrix(p.plant, d, CRef(qk), CRef(vk));
    Mdot = (Mdot + Mdot.transpose()).eval();
    lam_dot.noalias() = Jdot * X;
    lam_dot.noalias() += X.transpose() * Jdot.transpose();
    lam_dot.noalias() -= X.transpose() * Mdot * X;
    dD.noalias() = -D * lam_dot * D;
    Map<RowMat>(dDx.data() + k * n * n, n, n) = 0.5 * (dD + dD.transpose());
  }
}

// -- the reference check's inverse-kinematics path -------------------------------------------

// workspace.py's check_singularities in compiled code; its Python loop is the reference, with
// the same steps in the same order (tests/test_workspace_ik.py holds the two equal). From q0,
// damped Gauss-Newton steps toward each reference sample in turn, warm-started from the last
// solution extrapolated along the last step (_track_ahead).
struct ReferenceTracker {
  const Problem & p;
  Data d;
  Matrix6x J6;
  MatrixXd J, JJt, gram;
  VectorXd e, dq, step;
  Eigen::SelfAdjointEigenSolver<MatrixXd> eig;

  explicit ReferenceTracker(const Problem & prob)
      : p(prob), d(prob.plant), J6(Matrix6x::Zero(6, prob.nv)), J(prob.n, prob.nv),
        JJt(prob.n, prob.n), gram(prob.n, prob.n), e(prob.n), dq(prob.nv), step(prob.nv),
        eig(prob.n) {}

  // |e| of TaskSpaceModel.error(measure(q))
  double error_norm(const VectorXd & q, const double * x, const double * R) {
    pinocchio::forwardKinematics(p.plant, d, CRef(q));
    const pinocchio::SE3 & oMf = pinocchio::updateFramePlacement(p.plant, d, p.fid_plant);
    task_error(p, oMf.translation(), oMf.rotation(), x, R, e);
    return e.norm();
  }

  void jacobian(const VectorXd & q) { task_jacobian(p, d, J6, q, J); }

  double sigma_min_at(const VectorXd & q) {
    jacobian(q);
    return sigma_min(eig, gram, J);
  }

  // _track: q moves toward the sample; converged within tol, or within accept after the last
  bool track(VectorXd & q, const double * x, const double * R, int iterations, double tol,
             double accept) {
    for (int it = 0; it < iterations; ++it) {
      if (error_norm(q, x, R) < tol) return true;
      jacobian(q);
      JJt.noalias() = J * J.transpose();
      JJt.diagonal().array() += 1e-8;
      dq.noalias() = -(J.transpose() * JJt.partialPivLu().solve(e));
      const double norm = dq.norm();
      if (norm > 0.3) dq *= 0.3 / norm;  // small steps keep the iteration on the arm's branch
      pinocchio::integrate(p.plant, q, dq, step);
      q = step;
    }
    return error_norm(q, x, R) < accept;
  }
};

// Returns (status, k, q, sigma_min, stop): status 0 the whole path was followed, 1 the
// tracking lost the path at sample k (nothing more to say), 2 the stop `stop` (a row of
// `stops`: velocity index, configuration index, lower, upper) is passed at k, 3 sigma_min(J)
// < min_sigma at k (min_sigma <= 0: no such check). q and sigma_min at k.
nb::tuple track_reference(const Problem & p, In1 q0, In2 x, In2 R, double min_sigma, In2 stops) {
  const size_t K = x.shape(0);
  const int n = p.n;
  if (x.shape(1) != static_cast<size_t>(n) || q0.shape(0) != static_cast<size_t>(p.nq) ||
      (!p.rot.empty() && (R.shape(0) != K || R.shape(1) != 9)) ||
      (stops.shape(0) != 0 && stops.shape(1) != 4))
    throw std::invalid_argument("track_reference: array shapes do not match the problem");
  ReferenceTracker tr(p);
  VectorXd q = Map<const VectorXd>(q0.data(), p.nq), before(p.nq), previous(p.nq), ahead(p.nq);
  bool has_previous = false;
  int status = 0, stop = -1;
  size_t k = 0;
  double sigma = std::numeric_limits<double>::quiet_NaN();
  {
    nb::gil_scoped_release release;
    for (; k < K; ++k) {
      const double * xk = x.data() + k * n;
      const double * Rk = p.rot.empty() ? nullptr : R.data() + k * 9;
      const int iterations = k == 0 ? 100 : 20;
      before = q;
      bool converged = false;
      if (has_previous) {  // _track_ahead
        ahead = 2.0 * q - previous;
        converged = tr.track(ahead, xk, Rk, iterations, 1e-7, 1e-7);
        if (converged && (ahead - q).norm() <= 2.0 * (q - previous).norm() + 1e-9)
          q = ahead;
        else
          converged = tr.track(q, xk, Rk, iterations, 1e-7, 1e-5);
      } else {
        converged = tr.track(q, xk, Rk, iterations, 1e-7, 1e-5);
      }
      previous = before;
      has_previous = k > 0;  // the first step may be a long way from q0
      if (k == 0 && !converged) { status = 1; break; }
      sigma = tr.sigma_min_at(q);
      if (converged) {
        for (size_t s = 0; s < stops.shape(0) && stop < 0; ++s) {
          const double value = q[static_cast<int>(stops(s, 1))];
          if (value < stops(s, 2) || value > stops(s, 3)) stop = static_cast<int>(s);
        }
        if (stop >= 0) { status = 2; break; }
      }
      if (min_sigma > 0 && sigma < min_sigma) { status = 3; break; }
      if (!converged) { status = 1; break; }
    }
  }
  return nb::make_tuple(status, static_cast<long>(std::min(k, K)),
                        std::vector<double>(q.data(), q.data() + q.size()), sigma, stop);
}

nb::list names(const char * const * table, int count) {
  nb::list out;
  for (int i = 0; i < count; ++i) out.append(nb::str(table[i]));
  return out;
}

nb::list fields(const FieldSpec * table, int count) {
  nb::list out;
  for (int i = 0; i < count; ++i)
    out.append(nb::make_tuple(nb::str(table[i].name), nb::str(kSizeNames[table[i].size])));
  return out;
}

}  // namespace

NB_MODULE(_kernel, m) {
  m.doc() = "Compiled closed-loop rollouts of taskspace_fsmc (see simulation/compiled.py)";
  // The layouts, in order: names of the laws, stop codes and settings; (name, size) of the
  // fields of a gain set, a series row, a metrics row and a snapshot row.
  m.attr("LAWS") = names(kLawNames, LAW_COUNT);
  m.attr("STATUS") = names(kStatusNames, ST_COUNT);
  m.attr("SETTINGS") = names(kSettingNames, S_COUNT);
  m.attr("GAIN_FIELDS") = fields(kGainFields, G_COUNT);
  m.attr("SERIES_FIELDS") = fields(kSeriesFields, R_COUNT);
  m.attr("METRIC_FIELDS") = fields(kMetricFields, M_COUNT);
  m.attr("SNAPSHOT_FIELDS") = fields(kSnapshotFields, P_COUNT);
  m.attr("JOINT_LIMIT_FIELDS") = fields(kJointLimitFields, L_COUNT);
  m.attr("REFERENCES") = names(kReferenceNames, REF_COUNT);
  nb::class_<Tick>(m, "Tick")
      .def(nb::init<const Problem &, int, In1, In1, In1, In1, In1, In1, In2, In1, In1, double,
                    double, nb::object, nb::object, nb::object>(),
           nb::arg("problem"), nb::arg("law"), nb::arg("gains"), nb::arg("settings"),
           nb::arg("torque_limit"), nb::arg("force_limit"), nb::arg("torque_rate_limit"),
           nb::arg("posture"), nb::arg("limits"), nb::arg("loop_torque_limit"),
           nb::arg("loop_rate_limit"), nb::arg("dt"), nb::arg("max_gap_periods"),
           nb::arg("input_error"), nb::arg("timing_error"), nb::arg("result_error"))
      .def("reset", &Tick::reset)
      .def("set_circle", &Tick::set_circle)
      .def("set_point_to_point", &Tick::set_point_to_point)
      .def("set_pose", &Tick::set_pose)
      .def("set_sample", &Tick::set_sample)
      .def("set_measurement", &Tick::set_measurement)
      .def("step", &Tick::step, nb::arg("q"), nb::arg("qd"), nb::arg("t"), nb::arg("out"))
      .def("command", &Tick::command)
      .def_prop_ro("reference_kind", &Tick::reference_kind);
  nb::class_<Problem>(m, "Problem")
      .def(nb::init<const std::string &, const std::string &, int, int, std::vector<int>, double,
                    double>(),
           nb::arg("plant"), nb::arg("estimated"), nb::arg("plant_frame"),
           nb::arg("estimated_frame"), nb::arg("rows"), nb::arg("damping_threshold"),
           nb::arg("damping"))
      .def_ro("nq", &Problem::nq)
      .def_ro("nv", &Problem::nv)
      .def_ro("n", &Problem::n)
      .def("run", &run)
      .def("floor_us", &floor_us)
      .def("floor_full_us", &floor_full_us)
      .def("aba", &aba_plant)
      .def("stability_terms", &stability_terms)
      .def("track_reference", &track_reference);
}
