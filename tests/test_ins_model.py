"""The ``ins`` method's model, each piece against an independent oracle: measurement Jacobians
and the error-state transition against finite differences of the nonlinear functions, the
one-epoch and the batch transitions against each other, the Rauch-Tung-Striebel smoother against
the batch least-squares solution of the same linear problem, and the strapdown pre-integration
against the simulator's noise-free truth."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imulog.pipeline import ins
from imulog.pipeline.rts import smooth
from imulog.pipeline.strapdown import Increments, epoch_edges, exp_so3, preintegrate
from imulog.recorder.simulation import road_case, simulate_drive

RNG = np.random.default_rng(12)
EPS = 1e-7  # finite-difference step: error ~ EPS * second derivative, rounding ~ 1e-16 / EPS


def random_rotation() -> np.ndarray:
    return exp_so3(RNG.normal(size=3))


def inject(x: np.ndarray, C, M, v, ba, bg, ks=0.0, road=0.0, s=0.0):
    """The nominal state moved by the error ``x`` exactly as the filter does it."""
    return (
        exp_so3(x[ins.PHI]) @ C,
        exp_so3(np.array([0.0, x[12], x[13]])) @ M,
        v + x[ins.V],
        ba + x[ins.BA],
        bg + x[ins.BG],
        ks + x[ins.GS],
        road + x[ins.RD],
        s + x[ins.S],
    )


def numeric_jacobian(func, n_out: int) -> np.ndarray:
    J = np.zeros((n_out, ins.N_STATE))
    for i in range(ins.N_STATE):
        x = np.zeros(ins.N_STATE)
        x[i] = EPS
        J[:, i] = (np.asarray(func(x)) - np.asarray(func(np.zeros(ins.N_STATE)))) / EPS
    return J


@pytest.fixture()
def state():
    C, M = random_rotation(), random_rotation()
    return C, M, RNG.normal(size=3) * 10.0, RNG.normal(size=3) * 0.1, RNG.normal(size=3) * 1e-3


def test_non_holonomic_and_road_rows_are_the_derivatives(state) -> None:
    C, M, v, ba, bg = state
    body = 0.004

    def constrained(x):  # sideways and upward velocity in the vehicle frame
        Cx, Mx, vx, *_ = inject(x, C, M, v, ba, bg)
        vv = Mx @ Cx.T @ vx
        return [vv[1], vv[2]]

    def pitch_less_road(x):
        Cx, Mx, *_, road, _ = inject(x, C, M, v, ba, bg)
        return [math.asin((Cx @ Mx[0])[2]) - road]

    axes = C @ M.T
    rows = ins.non_holonomic_rows(axes, v, body)
    H = np.array([h for h, _ in rows])
    J = numeric_jacobian(constrained, 2)  # the body pitch's expected value is taken as known
    np.testing.assert_allclose(H, J, atol=1e-5 * np.abs(J).max())
    vv = M @ C.T @ v
    assert [z for _, z in rows] == pytest.approx([-vv[1], -vv[0] * body - vv[2]], abs=1e-12)
    h, z = ins.road_pitch_row(axes, 0.01)
    np.testing.assert_allclose(h, numeric_jacobian(pitch_less_road, 1)[0], atol=1e-6)
    assert z == pytest.approx(0.01 - math.asin((C @ M[0])[2]), abs=1e-12)


def test_forward_speed_jacobian_is_the_derivative(state) -> None:
    C, M, v, ba, bg = state

    def speed(x):
        Cx, Mx, vx, *_ = inject(x, C, M, v, ba, bg)
        return [(Cx @ Mx[0]) @ vx]

    h = ins.forward_speed_jacobians(v[None], C[None], M[None])[0]
    np.testing.assert_allclose(h, numeric_jacobian(speed, 1)[0], atol=1e-5)


def _epoch(T: float = 0.5) -> Increments:
    """One epoch of a car: turning 0.1 rad, 1 m/s^2 forward and g up, in the sensor frame."""
    return Increments(
        np.array([[0.01, -0.02, 0.1]]),
        np.array([[0.5, 0.1, 9.8 * T]]),
        np.array([T]),
        np.zeros((1, 3)),
        np.array([[0.5 * T * T / 2, 0.0, 9.8 * T * T / 2]]),
    )


def test_transition_is_the_derivative_of_the_prediction(state) -> None:
    """``Phi`` against finite differences of one epoch of the nonlinear prediction (nominal
    attitude, velocity, distance). First order in the epoch's rotation: the attitude's response to
    the gyro errors uses the mean of the attitudes at both ends, which is off by about
    ``|dtheta|^2 / 2`` relative (0.1 rad here: 0.5 %)."""
    C, M, v, ba, bg = state
    M = exp_so3(np.array([0.0, 0.0, 0.3]))  # a car's mount: up is up
    C = exp_so3(np.array([0.02, -0.01, 1.0]))
    inc, T, gn = _epoch(), 0.5, np.array([0.0, 0.0, -9.81])
    noise = ins.ProcessNoise(1e-4, 1e-7, np.zeros(ins.N_STATE))

    def step(x):
        Cx, Mx, vx, bax, bgx, ksx, road, s = inject(x, C, M, v, ba, bg)
        C1, v1, _ = ins.predict(Cx, vx, bax, bgx, ksx, Mx[2], inc, 0, gn)
        s1 = s + 0.5 * T * ((Cx @ Mx[0]) @ vx + (C1 @ Mx[0]) @ v1)
        return C1, Mx, v1, bax, bgx, ksx, road, s1

    C1, _, v1, _, _, _, _, _ = step(np.zeros(ins.N_STATE))
    dvn = C @ (inc.dv[0] - ba * T + np.cross(inc.dv_by_rate_bias[0], bg))
    h0 = ins.forward_speed_jacobians(v[None], C[None], M[None])[0]  # exact at the start here
    Phi, _, _ = ins.propagation_one(
        C, C1, v, v1, dvn, inc.dv_by_rate_bias[0], float(inc.dtheta[0] @ M[2]), M, T, noise, 0.0, h0
    )

    def error_after(x):
        Cx, Mx, vx, bax, bgx, ksx, road, s = step(x)
        phi = Rotation.from_matrix(Cx @ C1.T).as_rotvec()
        mu = Rotation.from_matrix(Mx @ M.T).as_rotvec()
        base = step(np.zeros(ins.N_STATE))
        return np.concatenate([vx - v1, phi, bax - ba, bgx - bg, mu[1:], [road, s - base[7], ksx]])

    J = numeric_jacobian(error_after, ins.N_STATE)
    scale = np.abs(J).max(axis=1, keepdims=True) + 1e-12
    assert np.abs((Phi - J) / scale).max() < 0.01


def test_one_epoch_and_batch_transitions_are_equal(state) -> None:
    """The forward filter's one-epoch path and the smoother's batch path are the same formulas."""
    n = 6
    C0 = np.stack([random_rotation() for _ in range(n)])
    C1 = np.stack([exp_so3(RNG.normal(size=3) * 0.05) @ c for c in C0])
    M = np.stack([random_rotation() for _ in range(n)])
    v0, v1, dvn, by_bias = (RNG.normal(size=(n, 3)) * 5 for _ in range(4))
    yaw, T, q = RNG.normal(size=n) * 0.1, np.full(n, 0.5), np.full(n, 1e-9)
    noise = ins.ProcessNoise(3e-5, 2e-7, RNG.uniform(1e-12, 1e-8, ins.N_STATE))
    h0 = RNG.normal(size=(n, ins.N_STATE))
    Phi, Q = ins.propagation(C0, C1, v0, v1, dvn, by_bias, yaw, M, T, noise, q, h0)
    for k in range(n):
        Phi1, Q1, _ = ins.propagation_one(
            C0[k],
            C1[k],
            v0[k],
            v1[k],
            dvn[k],
            by_bias[k],
            float(yaw[k]),
            M[k],
            float(T[k]),
            noise,
            float(q[k]),
            h0[k],
        )
        np.testing.assert_allclose(Phi1, Phi[k], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(Q1, Q[k], rtol=1e-12, atol=1e-24)


def test_smoother_equals_batch_least_squares() -> None:
    """A linear problem (position and velocity, noisy position fixes at some epochs) through a
    closed-loop error-state filter and :func:`imulog.pipeline.rts.smooth`: the smoothed states,
    their variances and the variance of a span's change equal the batch least-squares solution
    over all states at once (normal equations, covariance = inverse information), to rounding."""
    K, dt, q, r = 40, 0.5, 0.02, 0.3
    Phi = np.array([[1.0, dt], [0.0, 1.0]])
    Q = q * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
    P0 = np.diag([0.01, 1.0])
    rng = np.random.default_rng(3)
    seen = np.zeros(K + 1, dtype=bool)
    seen[[3, 9, 10, 20, 33, 40]] = True
    z = rng.normal(size=K + 1) * 2.0
    # forward filter in closed-loop error-state form
    x = np.zeros(2)
    P = P0.copy()
    rec_x, rec_P, rec_dx = [x.copy()], [P.copy()], [np.zeros(2)]
    H = np.array([1.0, 0.0])
    for k in range(1, K + 1):
        x, P = Phi @ x, Phi @ P @ Phi.T + Q
        dx = np.zeros(2)
        if seen[k]:
            gain = P @ H / (H @ P @ H + r)
            dx = gain * (z[k] - H @ x)
            P = P - np.outer(gain, H @ P)
        x = x + dx
        rec_x.append(x.copy())
        rec_P.append(P.copy())
        rec_dx.append(dx)
    rec_x = np.array(rec_x)
    sm = smooth(
        lambda k: rec_P[k],
        lambda lo, hi: (np.repeat(Phi[None], hi - lo, 0), np.repeat(Q[None], hi - lo, 0)),
        np.array(rec_dx),
        np.tile([0.0, 1.0], (K + 1, 1)),
        [(5, 25)],
        0,
    )
    # batch: minimise |x_0|^2_P0 + sum |x_k+1 - Phi x_k|^2_Q + sum |z - x|^2_r
    n = 2 * (K + 1)
    info = np.zeros((n, n))
    vec = np.zeros(n)
    info[:2, :2] += np.linalg.inv(P0)
    Qi = np.linalg.inv(Q)
    for k in range(K):
        A = np.zeros((2, n))
        A[:, 2 * k : 2 * k + 2] = -Phi
        A[:, 2 * k + 2 : 2 * k + 4] = np.eye(2)
        info += A.T @ Qi @ A
    for k in np.flatnonzero(seen):
        info[2 * k, 2 * k] += 1.0 / r
        vec[2 * k] += z[k] / r
    cov = np.linalg.inv(info)
    batch = (cov @ vec).reshape(K + 1, 2)
    np.testing.assert_allclose(rec_x + sm.err, batch, atol=1e-9)
    np.testing.assert_allclose(sm.var, np.diag(cov).reshape(K + 1, 2), rtol=1e-9)
    np.testing.assert_allclose(sm.var_h, np.diag(cov)[1::2], rtol=1e-9)  # h picks velocity
    span = cov[50, 50] + cov[10, 10] - 2 * cov[10, 50]  # position at 25 less position at 5
    assert sm.span_var[0] == pytest.approx(span, rel=1e-9)


def test_preintegration_follows_a_noise_free_drive() -> None:
    """Open-loop strapdown over 60 s of the simulator's hilly, turning drive (noise-free, error-
    free IMU at 100 Hz) in 0.5 s epochs: the velocity and attitude stay on the truth. The method
    is second order in the epoch's rotation (about 0.05 rad here); the bound, 0.005 m/s and
    0.002 deg, is two orders under what the sensor noise does in the same time."""
    opts = road_case("hills", seed=1)
    quiet = dataclasses.replace(
        opts.sensor,
        noise_density=0.0,
        gyro_noise_density=0.0,
        engine_vibration=0.0,
        road_vibration_per_speed=0.0,
        bias=(0.0, 0.0, 0.0),
        scale_factor=(0.0, 0.0, 0.0),
        gyro_bias=(0.0, 0.0, 0.0),
        gyro_turn_on_sigma=0.0,
        turn_on_bias_sigma=(0.0, 0.0, 0.0),
        bias_random_walk=0.0,
        gyro_scale_factor=(0.0, 0.0, 0.0),
    )
    sim = simulate_drive(dataclasses.replace(opts, sensor=quiet, rate_hz=100.0))
    imu, truth = sim.session.imu, {c: sim.truth[c].to_numpy() for c in sim.truth.column_names}
    g = json.loads(sim.truth.schema.metadata[b"imulog.truth"])["gravity"]
    t = (imu.stamp_ns - imu.stamp_ns[0]) / 1e9

    def attitude(i):
        return Rotation.from_euler(
            "ZYX", [truth["yaw"][i], -truth["vehicle_pitch"][i], truth["vehicle_roll"][i]]
        ).as_matrix()

    def velocity(i):
        return attitude(i) @ [truth[f"vehicle_velocity_{a}"][i] for a in "xyz"]

    i0 = int(np.searchsorted(t, 100.0))
    edges = epoch_edges(len(t), 50)
    edges = edges[(edges >= i0) & (edges <= i0 + 6000)]
    inc = preintegrate(t, imu.specific_force, imu.angular_rate, edges)
    C, v = attitude(i0), velocity(i0)
    for k in range(len(edges) - 1):
        C, v, _ = ins.predict(
            C,
            v,
            np.zeros(3),
            np.zeros(3),
            0.0,
            np.array([0.0, 0.0, 1.0]),
            inc,
            k,
            np.array([0.0, 0.0, -g]),
        )
    j = edges[-1]
    assert np.linalg.norm(v - velocity(j)) < 0.005
    assert np.degrees(Rotation.from_matrix(C @ attitude(j).T).magnitude()) < 0.002
