#!/usr/bin/env python3
"""Generate the example experiments in ``raw_examples/`` (fixed seed: anyone can regenerate them).

Usage::

    python raw_examples/generate.py                 # all experiments, into raw_examples/
    python raw_examples/generate.py --out DIR       # somewhere else
    python raw_examples/generate.py --only afm_rigid_electrolyte

The same seed gives the same bytes (the files are text, written with a fixed
number of significant digits); ``tests/workflow/test_generate.py`` checks it
against the committed files. Each experiment folder gets its raw files, its
``experiment.yaml`` and a ``truth.json`` with the parameters the data were
made from (the workflow never reads ``truth.json``; the tests compare the fits
with it).

Experiments
-----------
``afm_rigid_electrolyte``
    A silica colloid probe (R = 5 um) on a silica wafer in 1 mM NaCl: four
    approach-retract curves at piezo speeds 0.5, 2, 8 and 30 um/s. The force on
    the sphere is Reynolds drainage 6 pi mu R^2 (-dD/dt)/D (no slip) + DLVO
    (van der Waals with A = 0.8e-20 J, constant-potential double layer,
    Debye length of 1 mM, -30 mV on both surfaces) + a steep exponential hard
    wall (decay 0.2 nm) that makes the constant-compliance contact (van der
    Waals is evaluated at sqrt(D^2 + (0.2 nm)^2) so that it stays finite at
    contact: 0.4 % weaker at 3 nm, the start of the fit range), + the
    cantilever-body drag c (-dz/dt). The sphere separation D(t) follows from
    the force balance k (D - z) = F(D, dD/dt) with the base height z(t) (the
    sign convention of :mod:`ehd_pipeline.data`: tip = height + deflection),
    integrated with Radau (implicit; the
    problem is stiff). Then white force noise (15 pN), a baseline tilt
    (0.2 pN/nm of height, an optical interference artefact) and an offset are
    added, and the deflection is written in volts with the sensitivity in
    the header. The files carry no spring constant: ``experiment.yaml`` gives
    it under ``metadata`` (as for an instrument whose export omits it).
    Written in the generic text format of :mod:`ehd_pipeline.io.text`.

``sfa_dynamic_soft_film``
    Dynamic SFA: a glass sphere (R = 3 mm) oscillated by 0.5 nm at 50 Hz in
    glycerol-water (50 mPa s) about 16 mean distances from 50 nm to 20 um
    above a 20 um elastomer film (E = 1.5 MPa, nu = 0.49) bonded to glass.
    G' and G'' come from the nonlinear time-domain solver (harmonic
    extraction), plus 1 % noise; the workflow fits E (and slip) with the
    linear frequency-domain model (:mod:`ehd_pipeline.analysis.dynamic_fit`).

``sfa_feco_soft_oil``
    The approach of ``sfa_soft_layer_oil`` as raw FECO spectrometer frames
    (multi-page TIFF, its ``.feco.yaml`` sidecar, a mercury-lamp exposure, the
    motor/force series beside it), rendered with the tests' forward model
    ``tests/feco/render.py`` (characteristic matrices checked against ``tmm``):
    symmetric silvered mica in the oil, the elastomer under the mica (behind the
    silver); the last frame is the flattened contact, the reference.

The closed forms come from :mod:`ehd_pipeline.physics` (nothing is
re-implemented here except the force balance of the cantilever).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import yaml
from scipy.integrate import solve_ivp

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # run from a source tree without installing

from ehd_pipeline.physics import surface_forces as sf  # noqa: E402

#: The seed of every random draw (noise).
SEED = 20261213


# ----------------------------------------------------------------------------- writing helpers
def _g(x, digits=7):
    return (
        np.format_float_positional(x, precision=digits, unique=True, fractional=False, trim="-")
        if abs(x) >= 1e-3 or x == 0
        else np.format_float_scientific(x, precision=digits - 1, unique=False, trim="-")
    )


def _write_yaml(path: Path, doc: dict, header: str):
    text = yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100)
    path.write_text(header + text, encoding="utf-8")


def _write_json(path: Path, doc: dict):
    path.write_text(json.dumps(doc, indent=2, sort_keys=True) + "\n", encoding="utf-8")


# ----------------------------------------------------------------------------- AFM, rigid wall
RIGID = {
    "radius": 5.0e-6,  # m
    "viscosity": 8.9e-4,  # Pa s (water, 25 C)
    "temperature": 298.15,  # K
    "ionic_strength": 1.0,  # mol/m^3 (1 mM NaCl)
    "hamaker_constant": 0.8e-20,  # J
    "surface_potential": -0.030,  # V, both surfaces
    "spring_constant": 0.12,  # N/m
    "sensitivity": 45.0e-9,  # m/V
    "drag_coefficient": 2.0e-6,  # N s/m
    "hard_wall_force": 1.0e-6,  # N, at D = 0
    "hard_wall_decay": 0.2e-9,  # m
    "vdw_core": 0.2e-9,  # m: vdW taken at sqrt(D^2 + core^2) (finite at contact)
    "speeds": [0.5e-6, 2.0e-6, 8.0e-6, 30.0e-6],  # m/s
    "z_far": 1.0e-6,  # base height above contact at the start [m]
    "z_near": -40.0e-9,  # turning point (inside contact) [m]
    "n_points": 4000,  # per curve (approach + retract)
    "noise": 15e-12,  # N
    "tilt": 0.2e-3,  # N/m (0.2 pN/nm)
    "offset": 40e-12,  # N
    "contact_height": 2.5e-6,  # absolute piezo height of the contact [m]
}


def _dlvo(D, p, core=0.0):
    """DLVO force [N]; van der Waals at sqrt(D^2 + core^2) (a finite contact, see below)."""
    lam = sf.debye_length(p["ionic_strength"], p["temperature"])
    edl = sf.edl_force_sphere_plane(
        D,
        p["radius"],
        lam,
        p["surface_potential"],
        p["surface_potential"],
        model="constant_potential",
        temperature=p["temperature"],
    )
    vdw = sf.vdw_force_sphere_plane(
        np.sqrt(D * D + core * core), p["radius"], p["hamaker_constant"]
    )
    return edl + vdw


def _ramp(speed, z_far, z_near, n_points):
    t_half = (z_far - z_near) / speed
    rate = n_points / (2.0 * t_half)
    t = np.arange(n_points) / rate
    z = np.where(t <= t_half, z_far - speed * t, z_near + speed * (t - t_half))
    return t, z, (t > t_half).astype(int), t_half, rate


def rigid_curve(speed, p, rng):
    """One approach-retract curve on a rigid wall: (t, base height z, deflection d, segment)."""
    t, z, seg, t_half, rate = _ramp(speed, p["z_far"], p["z_near"], p["n_points"])
    k, c = p["spring_constant"], p["drag_coefficient"]
    c6 = 6.0 * np.pi * p["viscosity"] * p["radius"] ** 2

    def surface(D):
        return float(_dlvo(D, p, p["vdw_core"])) + p["hard_wall_force"] * np.exp(
            -D / p["hard_wall_decay"]
        )

    def rhs(tt, y):
        # y = ln(D / 1 nm); the force balance k (D - z) = F_s(D) + c (-dz/dt) + c6 (-dD/dt) / D
        # gives d ln D / dt = -[k (D - z) - F_s(D) - c (-dz/dt)] / c6
        D = np.exp(y[0]) * 1e-9
        if tt <= t_half:
            zz, zd = p["z_far"] - speed * tt, -speed
        else:
            zz, zd = p["z_near"] + speed * (tt - t_half), speed
        return [-(k * (D - zz) - surface(D) - c * (-zd)) / c6]

    def jac(tt, y):
        D = np.exp(y[0]) * 1e-9
        dD = 1e-4 * D
        slope = (surface(D + dD) - surface(D - dD)) / (2.0 * dD)
        return [[-D * (k - slope) / c6]]

    D0 = p["z_far"] + (surface(p["z_far"]) + c * speed) / k
    pieces, y0 = [], [np.log(D0 / 1e-9)]
    for lo, hi, mask in ((0.0, t_half, t <= t_half), (t_half, t[-1], t > t_half)):
        te = t[mask]
        sol = solve_ivp(
            rhs,
            (min(lo, te[0]), hi),
            y0,
            method="Radau",
            jac=jac,
            t_eval=te,
            rtol=1e-8,
            atol=1e-8,
            max_step=(hi - lo) / 100,
        )
        if not sol.success:
            raise RuntimeError(f"force balance failed at v = {speed} m/s: {sol.message}")
        pieces.append(sol.y[0])
        y0 = [sol.y[0, -1]]
    D = np.exp(np.concatenate(pieces)) * 1e-9
    deflection = D - z  # tip = height + deflection
    artefact = p["offset"] + p["tilt"] * z + rng.normal(0.0, p["noise"], t.size)
    return t, z, deflection + artefact / k, seg, rate


def _write_afm_text(path: Path, t, height, deflection_volts, seg, meta: dict):
    lines = ["# ehd_pipeline generic text format (see ehd_pipeline.io.text)"]
    for key, (value, unit) in meta.items():
        lines.append(f"# {key}: {value}" + (f" [{unit}]" if unit else ""))
    lines.append("time [s], height_piezo [um], deflection [V], segment")
    names = {0: "approach", 1: "retract"}
    for i in range(t.size):
        lines.append(
            f"{t[i]:.6e}, {height[i] * 1e6:.7f}, {deflection_volts[i]:.6e}, {names[int(seg[i])]}"
        )
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def make_afm_rigid(out: Path, seed: int = SEED) -> list[Path]:
    """The ``afm_rigid_electrolyte`` experiment (see the module docstring)."""
    p = RIGID
    folder = out / "afm_rigid_electrolyte"
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    written = []
    for speed in p["speeds"]:
        t, z, d, seg, rate = rigid_curve(speed, p, rng)
        height = p["contact_height"] + z
        name = f"silica_v{round(speed * 1e9):05d}nm_s.txt"
        meta = {
            "instrument": (
                "home-built colloid-probe AFM (synthetic, raw_examples/generate.py)",
                "",
            ),
            "sensitivity": (_g(p["sensitivity"] * 1e9), "nm/V"),
            "speed_approach": (_g(speed), "m/s"),
            "speed_retract": (_g(speed), "m/s"),
            "rate": (_g(rate), "Hz"),
            "date": ("2026-12-13", ""),
        }
        path = folder / name
        _write_afm_text(path, t, height, d / p["sensitivity"], seg, meta)
        written.append(path)
    lam = float(sf.debye_length(p["ionic_strength"], p["temperature"]))
    experiment = {
        "name": "silica sphere on silica in 1 mM NaCl (rigid, DLVO + drainage)",
        "description": "four approach speeds; the file exports lack the spring constant",
        "instrument": "afm",
        "probe": {"radius": p["radius"], "material": "silica sphere"},
        "fluid": {
            "name": "1 mM NaCl in water",
            "viscosity": p["viscosity"],
            "temperature": p["temperature"],
            "electrolyte_concentration": p["ionic_strength"],
        },
        "wall": {"material": "silica wafer", "model": "rigid"},
        "metadata": {"spring_constant": p["spring_constant"]},
        "analysis": {
            "models": ["drainage+drag+dlvo"],
            "free": ["hamaker_constant", "surface_potential_1", "drag_coefficient", "zero_offset"],
            "fixed": {"slip_length": 0.0, "surface_potential_2": p["surface_potential"]},
            "initial": {"hamaker_constant": 1.0e-20, "surface_potential_1": -0.02},
            "fit_range": {"min": 3.0e-9, "max": 300.0e-9},
            "edl_model": "constant_potential",
            "contact_methods": ["constant_compliance", "baseline_deviation"],
        },
        "runs": {
            "velocities": {
                "files": ["silica_v*.txt"],
                "description": "all four speeds, fitted globally",
            },
            "slowest": {
                "files": ["silica_v00500nm_s.txt"],
                "description": "the slowest curve alone (conservative force dominates)",
            },
        },
    }
    _write_yaml(
        folder / "experiment.yaml",
        experiment,
        "# generated by raw_examples/generate.py (do not edit; regenerate)\n",
    )
    truth = {
        "hamaker_constant": p["hamaker_constant"],
        "surface_potential_1": p["surface_potential"],
        "surface_potential_2": p["surface_potential"],
        "debye_length": lam,
        "drag_coefficient": p["drag_coefficient"],
        "spring_constant": p["spring_constant"],
        "radius": p["radius"],
        "viscosity": p["viscosity"],
        "contact_height": p["contact_height"],
        "seed": seed,
    }
    _write_json(folder / "truth.json", truth)
    return written + [folder / "experiment.yaml", folder / "truth.json"]


# ----------------------------------------------------------------------------- AFM, soft wall
SOFT = {
    "radius": 10.0e-6,  # m (glass sphere)
    "viscosity": 0.010,  # Pa s (about 60 wt% glycerol in water, 25 C)
    "youngs_modulus": 1.0e6,  # Pa (PDMS-like)
    "poisson_ratio": 0.5,
    "spring_constant": 1.0,  # N/m
    "speeds": [2.0e-6, 5.0e-6, 10.0e-6],  # m/s
    "z_far": 5.0e-6,  # drive start, above the undeformed wall [m]: far enough
    # that the drainage force there (~20 pN) is small
    "turn_gap": 10.0e-9,  # the drive reverses when the central gap reaches this [m]
    "n_points": 8000,  # per curve (approach + retract)
    "noise": 50e-12,  # N
    "tilt": 0.5e-3,  # N/m
    "offset": -80e-12,  # N
    "contact_height": 4.0e-6,  # absolute piezo height at the undeformed wall [m]
}


def _soft_scene(speed, p):
    return {
        "probe": {"radius": p["radius"]},
        "fluid": {"viscosity": p["viscosity"]},
        "wall": {
            "model": "half_space",
            "youngs_modulus": p["youngs_modulus"],
            "poisson_ratio": p["poisson_ratio"],
        },
        "spring": {"stiffness": p["spring_constant"]},
        "drive": {
            "start_separation": p["z_far"],
            "velocity": speed,
            "turn": {"central_gap": p["turn_gap"]},
            "stop": {"separation": p["z_far"]},
        },
        "numerics": {"grid_points": 120, "rtol": 1e-5, "save_profiles": False},
    }


def soft_curve(speed, p, rng):
    """One approach-retract curve on a soft half-space from the EHD solver."""
    from ehd_pipeline import solve
    from ehd_pipeline.solver import Scene

    res = solve(Scene.from_dict(_soft_scene(speed, p)))
    if not res.success:
        raise RuntimeError(f"the solver failed at v = {speed} m/s: {res.status}: {res.message}")
    t_turn = dict(res.events).get("turn")
    if t_turn is None:  # the name of the event may differ: take the drive's minimum
        t_turn = float(res.t[int(np.argmin(res.Z))])
    t_end = float(res.t[-1])
    t = np.arange(p["n_points"]) * (t_end / p["n_points"])
    Z = np.interp(t, res.t, res.Z)
    F = np.interp(t, res.t, res.F)
    seg = (t > t_turn).astype(int)
    deflection = F / p["spring_constant"]  # D = Z + F/k: tip = height + deflection
    artefact = p["offset"] + p["tilt"] * Z + rng.normal(0.0, p["noise"], t.size)
    return t, Z, deflection + artefact / p["spring_constant"], seg, p["n_points"] / t_end, res


def make_afm_soft(out: Path, seed: int = SEED) -> list[Path]:
    """The ``afm_soft_pdms`` experiment: EHD approach curves on a soft half-space."""
    p = SOFT
    folder = out / "afm_soft_pdms"
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed + 1)
    written, w0 = [], {}
    for speed in p["speeds"]:
        t, Z, d, seg, rate, res = soft_curve(speed, p, rng)
        w0[f"{speed:g}"] = float(np.max(res.w0))
        meta = {
            "instrument": ("colloid-probe AFM (synthetic, raw_examples/generate.py)", ""),
            "spring_constant": (_g(p["spring_constant"]), "N/m"),
            "probe_radius": (_g(p["radius"] * 1e6), "um"),
            "speed_approach": (_g(speed), "m/s"),
            "speed_retract": (_g(speed), "m/s"),
            "rate": (_g(rate), "Hz"),
            "date": ("2026-12-13", ""),
        }
        path = folder / f"pdms_v{round(speed * 1e9):05d}nm_s.txt"
        lines = ["# ehd_pipeline generic text format (see ehd_pipeline.io.text)"]
        lines += [f"# {k}: {v}" + (f" [{u}]" if u else "") for k, (v, u) in meta.items()]
        lines.append("time [s]\theight_piezo [nm]\tdeflection [nm]\tsegment")
        height = (p["contact_height"] + Z) * 1e9
        for i in range(t.size):
            lines.append(f"{t[i]:.6e}\t{height[i]:.4f}\t{d[i] * 1e9:.5f}\t{int(seg[i])}")
        path = path.with_suffix(".tsv")
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        written.append(path)
    experiment = {
        "name": "glass sphere on PDMS in 60 % glycerol (soft wall, EHD)",
        "description": "three approach speeds; the drive turns at a 10 nm central gap "
        "(no solid contact)",
        "instrument": "afm",
        "probe": {"radius": p["radius"], "material": "glass sphere"},
        "fluid": {
            "name": "60 wt% glycerol in water",
            "viscosity": p["viscosity"],
            "temperature": 298.15,
        },
        "wall": {
            "material": "PDMS 10:1, thick film",
            "model": "half_space",
            "youngs_modulus": 3.0e6,
            "poisson_ratio": p["poisson_ratio"],
        },
        "analysis": {
            "models": ["ehd"],
            "free": ["youngs_modulus", "zero_offset"],
            "fit_range": {"min": 5.0e-9, "max": 400.0e-9},
            "contact_methods": ["drainage_fit", "baseline_deviation", "ehd"],
            "segment": "approach",
        },
        "runs": {
            "speeds": {
                "files": ["pdms_v*.tsv"],
                "description": "all three speeds: one global EHD fit (shared "
                "modulus and zero) besides the per-curve fits",
            },
            **{
                f"v{round(v * 1e9):05d}nm_s": {"files": [f"pdms_v{round(v * 1e9):05d}nm_s.tsv"]}
                for v in p["speeds"]
            },
        },
    }
    _write_yaml(
        folder / "experiment.yaml",
        experiment,
        "# generated by raw_examples/generate.py (do not edit; regenerate)\n",
    )
    truth = {
        "youngs_modulus": p["youngs_modulus"],
        "poisson_ratio": p["poisson_ratio"],
        "viscosity": p["viscosity"],
        "radius": p["radius"],
        "spring_constant": p["spring_constant"],
        "contact_height": p["contact_height"],
        "max_central_deformation": w0,
        "seed": seed,
    }
    _write_json(folder / "truth.json", truth)
    return written + [folder / "experiment.yaml", folder / "truth.json"]


# ----------------------------------------------------------------------------- SFA, soft layer
SFA = {
    "radius": 1.4e-2,  # m, radius of curvature of the crossed cylinders
    "spring_constant": 165.0,  # N/m
    "speed": 137e-9,  # m/s drive
    "viscosity": 0.194,  # Pa s (a viscous oil)
    "youngs_modulus": 1.0e6,  # Pa
    "layer_thickness": 40e-6,  # m, bonded to the rigid substrate
    "poisson_ratio": 0.49,
    "start": 10.0e-6,  # drive start [m], from rest: far enough out that the
    # start-from-rest transient has decayed by the first profile
    # (a perturbation decays like exp(-k (D^2 - h^2) / (12 pi mu
    # R^2 v)), e^-10 from 3.5 um in; from 1 um it had not, and
    # the approach seen in the profiles still carried the start)
    "stop_gap": 30e-9,  # central gap at the last profile [m]
    "first_profile_gap": 300e-9,  # profiles recorded from this central gap on [m]
    "n_profiles": 24,
    "r_max": 200e-6,  # m
    "dr": 5e-6,  # m, spacing of the FECO positions
    "noise": 0.4e-9,  # m, FECO thickness resolution (1 sigma)
    "missing": 0.02,  # fraction of unresolved points (NaN)
}


def _sfa_solution(p):
    """The SFA approach (solver result) and the times of the recorded profiles [s]."""
    from ehd_pipeline import solve
    from ehd_pipeline.solver import Scene

    scene = {
        "probe": {"radius": p["radius"]},
        "fluid": {"viscosity": p["viscosity"]},
        "wall": {
            "model": "layer",
            "youngs_modulus": p["youngs_modulus"],
            "poisson_ratio": p["poisson_ratio"],
            "thickness": p["layer_thickness"],
        },
        "spring": {"stiffness": p["spring_constant"]},
        "drive": {
            "start_separation": p["start"],
            "velocity": p["speed"],
            "stop": {"central_gap": p["stop_gap"]},
        },
        "numerics": {"grid_points": 160, "rtol": 1e-5, "r_max": 3 * p["r_max"]},
    }
    res = solve(Scene.from_dict(scene))
    if not res.success:
        raise RuntimeError(f"the SFA solve failed: {res.status}: {res.message}")
    t_first = float(np.interp(-p["first_profile_gap"], -res.h0, res.t))
    times = np.floor(np.linspace(t_first, float(res.t[-1]), p["n_profiles"]) * 100.0) / 100.0
    return res, times


def _sfa_profiles(res, times, r):
    """h(|r|, t) [m] of the solution at the given times, linear in time between saves."""
    h = np.empty((times.size, np.size(r)))
    for i, ti in enumerate(times):
        k = min(int(np.searchsorted(res.t, ti)), res.t.size - 1)
        k0 = max(k - 1, 0)
        w = 0.0 if res.t[k] == res.t[k0] else (ti - res.t[k0]) / (res.t[k] - res.t[k0])
        prof = (1 - w) * np.asarray(res.h[k0]) + w * np.asarray(res.h[k])
        h[i] = np.interp(np.abs(r), res.r, prof)
    return h


def _sfa_series(res, rng, noise):
    """The SFA's time series every 0.5 s (covering every profile), rounded like a file."""
    t_end = float(res.t[-1])
    ts = np.append(np.arange(0.0, t_end, 0.5), t_end)
    return {
        "time": ts,
        "motor_position": np.round(np.interp(ts, res.t, res.Z), 12),
        "force": np.round(np.interp(ts, res.t, res.F), 9),
        "central_separation": np.round(
            np.interp(ts, res.t, res.h0) + rng.normal(0.0, noise, ts.size), 11
        ),
    }


def make_sfa(out: Path, seed: int = SEED) -> list[Path]:
    """The ``sfa_soft_layer_oil`` experiment: FECO film profiles of a soft layer."""
    from ehd_pipeline import FilmProfiles
    from ehd_pipeline.io.sfa_csv import write_sfa_csv

    p = SFA
    folder = out / "sfa_soft_layer_oil"
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed + 2)
    res, times = _sfa_solution(p)
    r = np.arange(0.0, p["r_max"] + 0.5 * p["dr"], p["dr"])
    h = _sfa_profiles(res, times, r)
    h = h + rng.normal(0.0, p["noise"], h.shape)
    h[rng.random(h.shape) < p["missing"]] = np.nan
    h = np.round(h, 11)
    h_err = np.full(h.shape, p["noise"])
    series = _sfa_series(res, rng, p["noise"])
    fp = FilmProfiles(
        r=r,
        t=times,
        h=h,
        h_err=h_err,
        series=series,
        metadata={
            "spring_constant": p["spring_constant"],
            "radius_of_curvature": p["radius"],
            "fluid": "viscous oil",
            "viscosity": p["viscosity"],
            "materials": "mica / soft elastomer layer on glass",
            "layer_thickness": p["layer_thickness"],
            "coordinate": "radial",
        },
    )
    written = write_sfa_csv(fp, folder / "approach_profiles.csv", layout="long")
    experiment = {
        "name": "soft elastomer layer approaching mica in viscous oil (SFA, FECO profiles)",
        "description": "film profiles h(r, t) from FECO during one approach at 137 nm/s",
        "instrument": "sfa",
        "probe": {"radius": p["radius"], "material": "mica on a cylindrical lens"},
        "fluid": {"name": "viscous oil", "viscosity": p["viscosity"], "temperature": 298.15},
        "wall": {
            "material": "elastomer layer bonded to glass",
            "model": "layer",
            "youngs_modulus": 2.0e6,
            "poisson_ratio": p["poisson_ratio"],
            "thickness": 30e-6,
        },  # nominal values: the starts of the fit
        # 280 grid nodes: at 48 the rim of the dimple of this thin (H << contact radius)
        # layer is not resolved and closes early; E and H converge to 0.1 % near 280
        "analysis": {
            "models": ["ehd"],
            "free": ["youngs_modulus", "layer_thickness", "zero_offset"],
            "grid_points": 280,
        },
        "runs": {"approach": {"files": ["approach_profiles.csv"]}},
    }
    _write_yaml(
        folder / "experiment.yaml",
        experiment,
        "# generated by raw_examples/generate.py (do not edit; regenerate)\n",
    )
    truth = {
        "youngs_modulus": p["youngs_modulus"],
        "layer_thickness": p["layer_thickness"],
        "poisson_ratio": p["poisson_ratio"],
        "viscosity": p["viscosity"],
        "radius_of_curvature": p["radius"],
        "spring_constant": p["spring_constant"],
        "speed": p["speed"],
        "seed": seed,
    }
    _write_json(folder / "truth.json", truth)
    return list(written) + [folder / "experiment.yaml", folder / "truth.json"]


# ----------------------------------------------------------------------------- SFA, FECO images
SFA_FECO = {
    "half_width": 100e-6,  # m, slit half-length imaged (at the sample)
    "pixel": 2e-6,  # m per image row at the sample
    "mica": 4.0e-6,  # m, both mica sheets together
    "medium_index": 1.47,  # the viscous oil (constant index)
    "silver": 42e-9,  # m, each mirror
    "contact_after": 30.0,  # s after the last profile: the contact (reference) frame
}


def _renderer():
    """The tests' forward model of FECO images (tmm-checked), loaded by path."""
    import importlib.util

    path = HERE.parent / "tests" / "feco" / "render.py"
    spec = importlib.util.spec_from_file_location("feco_render", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["feco_render"] = mod
    spec.loader.exec_module(mod)
    return mod


def make_sfa_feco(out: Path, seed: int = SEED) -> list[Path]:
    """The ``sfa_feco_soft_oil`` experiment: raw FECO images of the SFA approach."""
    import tifffile

    render = _renderer()
    p, q = SFA, SFA_FECO
    folder = out / "sfa_feco_soft_oil"
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed + 3)
    res, times = _sfa_solution(p)
    n = int(round(2 * q["half_width"] / q["pixel"])) + 1
    x = (np.arange(n) - n // 2) * q["pixel"]
    D = np.vstack([_sfa_profiles(res, times, x), np.zeros(n)])  # + flattened contact
    optics = render.Interferometer(
        mica_thickness=q["mica"], medium=q["medium_index"], silver_thickness=q["silver"]
    )
    # a dim exposure and a 0.3 nm instrument width: FECO resolution ~0.1 nm, as in practice
    camera = render.Camera(
        wavelength_first=538e-9,
        dispersion=0.25e-9,
        n_px=320,
        peak_counts=2000.0,
        resolution=0.3e-9,
        read_noise=8.0,
    )
    frames = render.render(D, optics, camera, engine="fast", seed=seed + 4)
    stack = folder / "approach.tif"
    tifffile.imwrite(stack, frames, photometric="minisblack", compression="zlib")
    hg = folder / "hg_lamp.tif"
    tifffile.imwrite(
        hg,
        render.mercury_frame(camera, n_slit=16, seed=seed + 5),
        photometric="minisblack",
        compression="zlib",
    )
    frame_times = [float(t) for t in times] + [float(times[-1]) + q["contact_after"]]
    sidecar = {
        "description": "FECO spectrometer frames of the approach, then the flattened contact",
        "frame_times": frame_times,
        "pixel_size": q["pixel"],
        "wavelength_axis": "x",
        "calibration": {"mercury_image": hg.name, "degree": 1},
        "reference_frame": -1,
        "interferometer": {
            "model": "symmetric",
            "medium": q["medium_index"],
            "silver_thickness": q["silver"],
        },
        "metadata": {
            "radius_of_curvature": p["radius"],
            "viscosity": p["viscosity"],
            "spring_constant": p["spring_constant"],
            "fluid": "viscous oil",
            "materials": "mica on a soft elastomer layer (behind the silver)",
            "layer_thickness": p["layer_thickness"],
        },
    }
    _write_yaml(
        folder / "approach.feco.yaml",
        sidecar,
        "# generated by raw_examples/generate.py (do not edit; regenerate)\n",
    )
    series = _sfa_series(res, rng, 0.4e-9)
    lines = ["time [s], motor_position [um], force [mN], central_separation [nm]"]
    lines += [
        f"{t:.2f}, {z * 1e6:.6f}, {f * 1e3:.6f}, {c * 1e9:.2f}"
        for t, z, f, c in zip(
            series["time"], series["motor_position"], series["force"], series["central_separation"]
        )
    ]
    (folder / "approach.series.csv").write_text("\n".join(lines) + "\n")
    experiment = {
        "name": "soft elastomer under mica approaching mica in viscous oil (SFA, raw FECO images)",
        "description": "FECO spectrometer frames of one approach at 137 nm/s, traced to h(x, t) "
        "on loading",
        "instrument": "sfa",
        "probe": {"radius": p["radius"], "material": "mica on a cylindrical lens"},
        "fluid": {"name": "viscous oil", "viscosity": p["viscosity"], "temperature": 298.15},
        "wall": {
            "material": "elastomer layer bonded to glass, under the mica",
            "model": "layer",
            "youngs_modulus": 2.0e6,
            "poisson_ratio": p["poisson_ratio"],
            "thickness": p["layer_thickness"],
        },
        # the contact frame (D = 0 by definition) is the reference, not data: fit the approach
        "analysis": {
            "models": ["ehd"],
            "free": ["youngs_modulus", "zero_offset"],
            "grid_points": 280,
            "times": [frame_times[0], frame_times[-2]],
        },
        "runs": {"approach": {"files": [stack.name]}},
    }
    _write_yaml(
        folder / "experiment.yaml",
        experiment,
        "# generated by raw_examples/generate.py (do not edit; regenerate)\n",
    )
    truth = {
        "youngs_modulus": p["youngs_modulus"],
        "layer_thickness": p["layer_thickness"],
        "poisson_ratio": p["poisson_ratio"],
        "viscosity": p["viscosity"],
        "radius_of_curvature": p["radius"],
        "spring_constant": p["spring_constant"],
        "speed": p["speed"],
        "mica_thickness": q["mica"],
        "seed": seed,
    }
    _write_json(folder / "truth.json", truth)
    return [
        stack,
        hg,
        folder / "approach.feco.yaml",
        folder / "approach.series.csv",
        folder / "experiment.yaml",
        folder / "truth.json",
    ]


# ----------------------------------------------------------------------------- dynamic SFA
SFA_DYN = {
    "radius": 3.0e-3,  # m (glass sphere of a dynamic SFA)
    "viscosity": 0.050,  # Pa s (glycerol-water)
    "frequency": 50.0,  # Hz
    "amplitude": 0.5e-9,  # m, drive (separation) amplitude
    "youngs_modulus": 1.5e6,  # Pa, elastomer film
    "poisson_ratio": 0.49,
    "layer_thickness": 20e-6,  # m, bonded to glass
    "distances": (50e-9, 20e-6, 16),  # m, log-spaced mean distances
    "noise": 0.01,  # relative noise of G', G'' (of |G|)
}


def make_sfa_dynamic(out: Path, seed: int = SEED) -> list[Path]:
    """The ``sfa_dynamic_soft_film`` experiment: G', G'' against D on a soft film.

    The truth is the full nonlinear time-domain solver (the sphere oscillated by
    0.5 nm at 50 Hz about each mean distance, four periods from rest, the
    fundamental of the force over the last two), an independent route from the
    linear frequency-domain model the workflow fits; then 1 % noise of |G| on
    G' and G''.
    """
    from ehd_pipeline.data import DynamicResponse
    from ehd_pipeline.io.dynamic_csv import write_dynamic_csv
    from ehd_pipeline.solver.oscillation import time_domain_response
    from ehd_pipeline.solver.scene import Scene

    p = SFA_DYN
    folder = out / "sfa_dynamic_soft_film"
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed + 5)
    D = np.geomspace(*p["distances"][:2], p["distances"][2])
    sc = Scene.from_dict(
        {
            "probe": {"radius": p["radius"]},
            "fluid": {"viscosity": p["viscosity"]},
            "wall": {
                "model": "layer",
                "youngs_modulus": p["youngs_modulus"],
                "poisson_ratio": p["poisson_ratio"],
                "thickness": p["layer_thickness"],
            },
            "drive": {
                "start_separation": float(D.max()),
                "velocity": 1e-9,
                "stop": {"separation": float(D.min())},
            },
            "numerics": {"grid_points": 100, "rtol": 1e-6, "save_profiles": False},
        }
    )
    td = time_domain_response(
        sc, D, frequency=p["frequency"], amplitude=p["amplitude"], periods=4, discard=2
    )
    if not td.success:
        raise RuntimeError(f"time-domain truth failed: {td.status}")
    sig = p["noise"] * np.abs(td.G)
    sig = np.array([float(_g(x, 3)) for x in sig])
    G1 = np.array([float(_g(x)) for x in td.storage + sig * rng.standard_normal(D.size)])
    G2 = np.array([float(_g(x)) for x in td.loss + sig * rng.standard_normal(D.size)])
    resp = DynamicResponse(
        distance=np.array([float(_g(x)) for x in D]),
        storage=G1,
        loss=G2,
        frequency=p["frequency"],
        storage_err=sig,
        loss_err=sig,
        amplitude=p["amplitude"],
        metadata={
            "radius_of_curvature": p["radius"],
            "viscosity": p["viscosity"],
            "fluid": "glycerol-water",
            "materials": "glass sphere / elastomer film on glass",
            "layer_thickness": p["layer_thickness"],
        },
    )
    data = write_dynamic_csv(resp, folder / "oscillation_50Hz.csv")
    experiment = {
        "name": "dynamic SFA on a soft elastomer film (G', G'' before contact)",
        "description": "0.5 nm oscillation at 50 Hz about mean distances 50 nm - 20 um",
        "instrument": "sfa",
        "probe": {"radius": p["radius"], "material": "glass sphere"},
        "fluid": {"name": "glycerol-water", "viscosity": p["viscosity"], "temperature": 298.15},
        "wall": {
            "material": "elastomer film bonded to glass",
            "model": "layer",
            "youngs_modulus": 3.0e6,
            "poisson_ratio": p["poisson_ratio"],
            "thickness": p["layer_thickness"],
        },  # nominal: the start of the fit
        "analysis": {"models": ["dynamic"], "free": ["youngs_modulus", "slip_length"]},
        "runs": {"oscillation_50Hz": {"files": ["oscillation_50Hz.csv"]}},
    }
    _write_yaml(
        folder / "experiment.yaml",
        experiment,
        "# generated by raw_examples/generate.py (do not edit; regenerate)\n",
    )
    truth = {
        k: p[k]
        for k in (
            "youngs_modulus",
            "poisson_ratio",
            "layer_thickness",
            "viscosity",
            "radius",
            "frequency",
            "amplitude",
            "noise",
        )
    }
    truth.update(
        {"slip_length": 0.0, "seed": seed, "truth_route": "time-domain solver, harmonic extraction"}
    )
    _write_json(folder / "truth.json", truth)
    return [data, folder / "experiment.yaml", folder / "truth.json"]


GENERATORS = {
    "afm_rigid_electrolyte": make_afm_rigid,
    "afm_soft_pdms": make_afm_soft,
    "sfa_soft_layer_oil": make_sfa,
    "sfa_feco_soft_oil": make_sfa_feco,
    "sfa_dynamic_soft_film": make_sfa_dynamic,
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=HERE, help="target folder (default: raw_examples/)")
    ap.add_argument(
        "--only",
        action="append",
        choices=sorted(GENERATORS),
        help="generate only this experiment (repeatable)",
    )
    ap.add_argument("--seed", type=int, default=SEED)
    args = ap.parse_args(argv)
    for name in args.only or GENERATORS:
        files = GENERATORS[name](args.out, args.seed)
        size = sum(f.stat().st_size for f in files)
        print(f"{name}: {len(files)} files, {size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
