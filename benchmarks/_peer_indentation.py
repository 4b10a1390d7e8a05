"""Peer reference values for contact mechanics (E and contact point).

Not a benchmark (a leading underscore keeps it out of ``benchmarks/run.py``): it makes the
test data in ``tests/data/peers/`` in a separate virtual environment with the peers.

Runs PEER software -- nanite (GPL-3) and PyFMLab (PyFMReader + PyFMRheo,
MIT) -- on the real AFM files in ``../shared/data/afm`` and records, per
curve, what they fit.  No code of those packages is copied here: they are
imported from a separate virtual environment (the "peer venv"), never from
the project's own venv.

Set-up (once, outside the repo)::

    python3 -m venv /tmp/peer-venv
    /tmp/peer-venv/bin/pip install nanite==4.2.1 nanite-model-sneddon-spher==1.0.2
    # PyFMLab is not on PyPI: install its two libraries from a checkout of
    # github.com/DyNaMo-INSERM/PyFMlab_DyNaMo (commit 73cd0f6)
    /tmp/peer-venv/bin/pip install ./PyFMReader_DyNaMo ./PyFMRheo_DyNaMo

Run (from the repository root)::

    /tmp/peer-venv/bin/python benchmarks/_peer_indentation.py \
        --project-python /work/main/.venv/bin/python

This writes ``tests/data/peers/nanite_indentation.json`` and
``tests/data/peers/bruker_peers.json``; ``--skip-files`` leaves the first
untouched and (re)writes only the Bruker file (``--fv-limit N``: the first N
curves of the force volume only).  Only the sources are needed from the
PyFMLab checkout (``git archive HEAD PyFMReader_DyNaMo/src ...``: some of its
test files are large blobs a partial clone may lack).

Bruker part, per curve: nanite hertz_para (contact free, whole approach;
raw and standard preprocessing; E with the contact held at each nanite POC
estimate; a contact scan around its own contact; a depth scan of the fit
range), PyFMLab's doHertzFit with its GUI defaults (contact started at its
RoV estimate) and PyFMLab's HertzModel started at nanite's contact, and, for
comparison, the project's own fit (ehd_pipeline's default preprocessing, then
``fit_indentation``: contact free, profiled start), run in the project's
python during the export.  ``20200904_Egel4-Z1.0_00025.spm`` is the single
curve, ``20200903_Egel2.0_00023.spm`` the 16 x 16 force volume.  The Bruker curves (which
afmformats cannot read) are exported by the project's own loader
(``ehd_pipeline.load``) in a subprocess run with ``--project-python`` and
``PYTHONPATH=<repo root>``; the export goes to a temporary directory only.

Coordinates.  nanite's x axis is "tip position" = height + force / k
(``compute_tip_position``), with the height axis pointing away from the
sample (it decreases during the approach) and force/k the deflection;
a larger tip position is farther from the sample, and indentation is
``contact_point - tip_position``.  For files with a "height (measured)"
column (JPK, afmformats exports, ...) that column is used; for the Bruker
curves the project loader's ``height_piezo`` is used as height.  After
``correct_tip_offset`` nanite shifts the tip position so that the estimated
contact point is at 0; ``tip_offset`` (the absolute tip position of that
estimate) is recorded so that ``cp_abs = contact_point + tip_offset``.
"""

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time
import warnings
import zipfile

import numpy as np

REPO = pathlib.Path(__file__).resolve().parent.parent
DATA = REPO.parent / "shared" / "data" / "afm"
if not DATA.exists():
    DATA = pathlib.Path("/work/shared/data/afm")

NU = 0.5
R_DEFAULT = 10e-6
CONE_ALPHA = 25.0  # nanite's default half-opening angle for hertz_cone [deg]
POC_METHOD = "deviation_from_baseline"  # nanite's default POC method
STD_PREPROC = [
    "compute_tip_position",
    "correct_force_offset",
    "correct_tip_offset",
    "correct_split_approach_retract",
]
RAW_PREPROC = ["compute_tip_position"]

# Calibrations supplied where the file has none.  They are the values the
# afmformats test-suite itself supplies (tests/test_fmt_workshop.py,
# tests/test_fmt_ntmdt_txt.py, tests/test_fmt_jpk_single.py); they are
# conventions for the comparison, not real calibrations of those probes.
WS_CAL = {"spring constant": 20.0, "sensitivity": 0.01e-6}

# name -> settings.  "models": extra models fitted with the standard
# preprocessing ("sneddon_spher", "hertz_cone").
FILES = [
    dict(name="fmt-jpk-fd_spot3-0192.jpk-force", models=["sneddon_spher", "hertz_cone"]),
    dict(
        name="fmt-jpk-fd_single_tilted-baseline-drift-mitotic_2021-01-29.jpk-force",
        models=["sneddon_spher", "hertz_cone"],
    ),
    dict(
        name="fmt-jpk-fd_single_tilted-baseline-shift-adyp_2023-06-26.jpk-force",
        models=["sneddon_spher", "hertz_cone"],
    ),
    dict(
        name="fmt-jpk-cc_pr14-brain-2021.06.30.jpk-force",
        modality="creep-compliance",
        models=["sneddon_spher"],
    ),
    dict(
        name="fmt-jpk-sr_cell1-0008.jpk-force",
        modality="stress-relaxation",
        models=["sneddon_spher"],
    ),
    dict(
        name="fmt-jpk-fd_single-modified_2023.jpk-force",
        meta_override={"spring constant": 12.0},
        calibration_note="spring constant absent from file; 12 N/m "
        "supplied, as afmformats' test_fmt_jpk_single "
        "does",
        models=[],
    ),
    dict(name="fmt-jpk-fd_map0d_extracted.jpk-force-map", models=[]),
    dict(name="fmt-jpk-fd_map1d_2016-11-07.jpk-force-map", models=[]),
    dict(name="fmt-jpk-fd_map2x2_extracted.jpk-force-map", models=[]),
    dict(name="fmt-jpk-fd_2020.02.07-16.29.05.036.jpk-qi-data", models=[]),
    dict(name="fmt-jpk-fd_qi-data-2021.04.13.jpk-qi-series", models=[]),
    dict(name="fmt-hdf5-fd_version_0.13.3.h5", models=["sneddon_spher"]),
    dict(name="fmt-tab-fd_version_0.13.3.tab", models=["sneddon_spher"]),
    dict(
        name="fmt-igor-fd_SiN_FD_plot.ibw",
        models=[],
        note="no approach/retract split in the file: nanite fits segment 0 (all points)",
    ),
    dict(
        name="fmt-afm-workshop-fd_single_2020-02-14_13.41.25.csv",
        meta_override={"spring constant": WS_CAL["spring constant"]},
        calibration_note="force column already in N; spring constant "
        "(needed for tip position) not in file: 20 N/m "
        "supplied (afmformats' test value)",
        models=[],
    ),
    dict(
        name="fmt-afm-workshop-fd_single_2018-08-01_13.06.09.csv",
        meta_override=WS_CAL,
        calibration_note="k = 20 N/m and sensitivity = 10 nm/V supplied (afmformats' test values)",
        models=[],
    ),
    dict(
        name="fmt-afm-workshop-fd_mapping_16_2018-08-01_13.07.zip",
        meta_override=WS_CAL,
        calibration_note="k = 20 N/m and sensitivity = 10 nm/V supplied (afmformats' test values)",
        models=[],
    ),
    dict(
        name="fmt-ntmdt-txt-fd_2015_01_17_gel4-0,1_mQ_adh_6B_Curve_DFL_Height_51.txt",
        meta_override={"spring constant": 0.055, "sensitivity": 61.0},
        calibration_note="k = 0.055 N/m and sensitivity = 61 m/A "
        "supplied (afmformats' test_fmt_ntmdt_txt values)",
        models=[],
    ),
    dict(
        name="fmt-chiaro-txt_AEBP1_Indentation_002.zip",
        unzip=True,
        radius="header",
        models=["sneddon_spher"],
    ),
    # recordings nanite's tests call bad: fitted, but flagged
    dict(name="fmt-jpk-fd_single_bad_2017-01-16_1.jpk-force", bad=True, models=[]),
    dict(name="fmt-jpk-fd_map_bad_2013-05-27_1.jpk-force-map", bad=True, models=[]),
]

NOT_FITTED = {
    "fmt-jpk-cl_calibration_force-save-2015.02.04-11.25.21.294.jpk-force": 'afmformats raises MissingMetaDataError "Missing meta data: '
    "'['spring constant', 'sensitivity']'\"; it is a calibration curve "
    "on a hard substrate (no indentation to fit), so no calibration is "
    "invented for it",
    "map-data-2021.11.05-17.37.44.432.jpk-force-map": 'afmformats 0.18.7 raises FileFormatNotSupportedError "Could not '
    'determine file format recipe" (9-segment protocol), so nanite '
    "cannot open it",
    "20200904_Egel4-Z1.0_00025.spm": 'nanite/afmformats: ValueError "Unsupported file extension"; '
    "fitted instead by nanite on the project loader's export and by "
    "PyFMLab (see bruker_peers.json)",
    "20200903_Egel2.0_00023.spm": 'nanite/afmformats: ValueError "Unsupported file extension"; '
    "fitted instead by nanite on the project loader's export and by "
    "PyFMLab (see bruker_peers.json)",
}


def _f(x):
    """JSON-safe float"""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def versions():
    import afmformats
    import lmfit
    import nanite

    out = {
        "nanite": nanite.__version__,
        "afmformats": afmformats.__version__,
        "lmfit": lmfit.__version__,
        "numpy": np.__version__,
        "python": sys.version.split()[0],
    }
    try:
        from importlib.metadata import version

        out["nanite-model-sneddon-spher"] = version("nanite-model-sneddon-spher")
        out["pyfmreader_dynamo"] = version("pyfmreader_dynamo")
        out["pyfmrheo_dynamo"] = version("pyfmrheo_dynamo")
    except Exception:  # noqa: BLE001
        pass
    return out


# ---------------------------------------------------------------- nanite
def _as_force_distance(ds, approach_seg=0, retract_seg=1):
    """Build a nanite Indentation (float64 columns) from the approach and
    retract segments of a curve; for creep-compliance / stress-relaxation
    curves the pauses are dropped."""
    import nanite

    seg = np.asarray(ds["segment"])
    keep = (seg == approach_seg) | (seg == retract_seg)
    data = {}
    for col in ds.columns:
        if col == "segment":
            continue
        data[col] = np.asarray(ds[col], dtype=float)[keep]
    data["segment"] = np.where(seg[keep] == approach_seg, 0, 1)
    md = dict(ds.metadata)
    md["imaging mode"] = "force-distance"
    md["segment count"] = 2
    md["point count"] = int(np.sum(keep))
    return nanite.Indentation(data=data, metadata=_clean_meta(md))


def _clean_meta(md):
    import afmformats.meta as am

    known = set(am.DEF_ALL)
    return {k: v for k, v in md.items() if k in known}


def open_curves(spec, tmpdir):
    """Return (list of Indentation, path used, notes)"""
    import afmformats
    import nanite

    path = DATA / spec["name"]
    notes = []
    if spec.get("unzip"):
        with zipfile.ZipFile(path) as arc:
            txt = [n for n in arc.namelist() if n.endswith(".txt")][0]
            arc.extract(txt, tmpdir)
        path = pathlib.Path(tmpdir) / txt
        notes.append(f"unzipped {txt} to a temporary directory")
    mo = spec.get("meta_override", {})
    modality = spec.get("modality")
    if modality is None:
        grp = nanite.IndentationGroup(path, meta_override=mo or None)
        curves = list(grp)
        if any(np.asarray(c["force"]).dtype != np.float64 for c in curves):
            # nanite's fit hash cannot hash float32 parameters
            notes.append("float32 columns cast to float64")
            curves = [_as_force_distance(c) for c in curves]
        return curves, path, notes
    data = afmformats.load_data(path, modality=modality, meta_override=mo or None)
    out = []
    for ds in data:
        seg = np.asarray(ds["segment"])
        if modality == "creep-compliance":  # approach, pause, retract
            app, ret = 0, 2
        else:  # stress-relaxation: pause, approach, pause, retract
            segs = sorted(set(seg.tolist()))
            app, ret = (1, 3) if len(segs) == 4 else (segs[0], segs[-1])
        notes.append(
            f"{modality}: segments {app} (approach) and {ret} "
            f"(retract) kept as a force-distance curve; pauses "
            f"dropped"
        )
        out.append(_as_force_distance(ds, app, ret))
    return out, path, notes


def model_params(idnt, model_key, R):
    # not idnt.get_initial_fit_parameters: that returns the previous
    # fit's params_initial, which nanite keeps across preprocessing changes
    from nanite.fit import guess_initial_parameters

    params = guess_initial_parameters(
        idnt, model_key=model_key, common_ancillaries=True, model_ancillaries=False
    )
    if "R" in params:
        params["R"].set(value=R, vary=False)
    if "alpha" in params:
        params["alpha"].set(value=CONE_ALPHA, vary=False)
    params["nu"].set(value=NU, vary=False)
    params["baseline"].set(vary=True)
    return params


def nanite_fit(
    idnt,
    model_key,
    R,
    preprocessing,
    poc_method=POC_METHOD,
    cp_initial=None,
    cp_vary=True,
    baseline_vary=True,
    range_x=(0, 0),
):
    """Fit one curve; return the record (range_x: nanite's absolute tip-position window,
    (0, 0) = the whole approach)"""
    options = {}
    if "correct_tip_offset" in preprocessing:
        options = {"correct_tip_offset": {"method": poc_method}}
    rec = {
        "model": model_key,
        "preprocessing": list(preprocessing),
        "preprocessing_options": options,
        "segment": "approach",
        "range": (
            "full approach (range_x=(0, 0), absolute)"
            if tuple(range_x) == (0, 0)
            else f"tip position in [{range_x[0]:.6g}, {range_x[1]:.6g}] m (absolute)"
        ),
        "weight_cp": False,
        "nu": NU,
        "baseline_vary": baseline_vary,
    }
    with warnings.catch_warnings(record=True) as wrn:
        warnings.simplefilter("always")
        idnt.apply_preprocessing(preprocessing, options=options)
        tip_shifted = np.array(idnt["tip position"])
        idnt.apply_preprocessing(["compute_tip_position"])
        tip_abs = np.array(idnt["tip position"])
        idnt.apply_preprocessing(preprocessing, options=options)
        params = model_params(idnt, model_key, R)
        if cp_initial is not None:
            params["contact_point"].set(value=cp_initial)
        params["contact_point"].set(vary=cp_vary)
        params["baseline"].set(vary=baseline_vary)
        if not baseline_vary:
            params["baseline"].set(value=0)
        cp0 = params["contact_point"].value
        idnt.fit_model(
            model_key=model_key,
            params_initial=params,
            range_x=tuple(range_x),
            range_type="absolute",
            x_axis="tip position",
            y_axis="force",
            segment="approach",
            weight_cp=False,
        )
    fp = idnt.fit_properties
    pf = fp["params_fitted"]
    offset = float(np.median(tip_abs - tip_shifted))
    rec.update(
        {
            "R": _f(pf["R"].value) if "R" in pf else None,
            "alpha_deg": _f(pf["alpha"].value) if "alpha" in pf else None,
            "E": _f(pf["E"].value),
            "E_stderr": _f(pf["E"].stderr),
            "contact_point": _f(pf["contact_point"].value),
            "contact_point_stderr": _f(pf["contact_point"].stderr),
            "tip_offset": _f(offset),
            "contact_point_abs": _f(pf["contact_point"].value + offset),
            "baseline": _f(pf["baseline"].value),
            "chi_sqr": _f(fp.get("chi_sqr")),
            "n_fit": int(np.sum(np.asarray(idnt["fit range"], dtype=bool))),
            "cp_initial": _f(cp0),
            "success": bool(fp.get("success", False)),
        }
    )
    msgs = sorted({f"{w.category.__name__}: {str(w.message)[:160]}" for w in wrn})
    if msgs:
        rec["warnings"] = msgs
    return rec


def curve_info(idnt):
    seg = np.asarray(idnt["segment"])
    md = idnt.metadata
    return {
        "n_points": int(seg.size),
        "n_approach": int(np.sum(seg == 0)),
        "spring_constant": _f(md.get("spring constant")),
        "height_column": (
            "height (measured)" if "height (measured)" in idnt.columns_innate else "height (piezo)"
        ),
    }


def chiaro_header(path):
    out = {}
    with open(path, encoding="latin-1") as fd:
        for _ in range(60):
            line = fd.readline().rstrip("\n")
            parts = line.split("\t")
            if line.startswith("Tip radius (um)"):
                out["tip_radius_m"] = float(parts[1]) * 1e-6
            elif line.startswith("k (N/m)"):
                out["k_N_per_m"] = float(parts[1])
            elif line.startswith("E[eff] (Pa)"):
                out["E_eff_Pa"] = float(parts[1])
            elif line.startswith("E[v=0.500] (Pa)"):
                out["E_nu0.5_Pa"] = float(parts[1])
            elif line.startswith("Model:"):
                out["model"] = line.split(":", 1)[1].strip()
            elif line.startswith("P[max] (uN)"):
                out["P_max_N"] = float(parts[1]) * 1e-6
    return out


def run_nanite_files(quick=False):
    results = []
    with tempfile.TemporaryDirectory() as tmpdir:
        for spec in FILES:
            name = spec["name"]
            t0 = time.perf_counter()
            entry = {"file": name, "curves": []}
            if spec.get("calibration_note"):
                entry["calibration"] = spec["calibration_note"]
            if spec.get("note"):
                entry["note"] = spec["note"]
            if spec.get("bad"):
                entry["bad_recording"] = (
                    "nanite's tests call this recording bad: the values are "
                    "what nanite returns, NOT references; a fit of ours "
                    "should refuse or flag this curve"
                )
            try:
                curves, path, notes = open_curves(spec, tmpdir)
            except BaseException as exc:  # afmformats errors are Base
                entry["error"] = f"{type(exc).__name__}: {exc}"
                results.append(entry)
                continue
            entry["notes"] = notes
            R = R_DEFAULT
            if spec.get("radius") == "header":
                hdr = chiaro_header(path)
                entry["header"] = hdr
                R = hdr["tip_radius_m"]
            entry["R_used"] = R
            for ii, idnt in enumerate(curves):
                crec = {"index": ii, **curve_info(idnt), "fits": []}
                todo = [("hertz_para", RAW_PREPROC, "raw")]
                todo.append(("hertz_para", STD_PREPROC, "standard"))
                for mk in spec.get("models", []):
                    todo.append((mk, STD_PREPROC, "standard"))
                for mk, pre, label in todo:
                    try:
                        rec = nanite_fit(idnt, mk, R, pre)
                        rec["config"] = label
                    except BaseException as exc:
                        rec = {
                            "model": mk,
                            "config": label,
                            "error": f"{type(exc).__name__}: {exc}",
                        }
                    crec["fits"].append(rec)
                entry["curves"].append(crec)
            entry["seconds"] = round(time.perf_counter() - t0, 2)
            results.append(entry)
            print(f"{name}: {len(entry['curves'])} curve(s) {entry['seconds']} s", file=sys.stderr)
    return results


def self_check_spot3():
    """Reproduce nanite's test_indent.test_fitting (E = 14741.96 Pa)"""
    import nanite
    import nanite.model

    idnt = nanite.IndentationGroup(DATA / FILES[0]["name"])[0]
    idnt.apply_preprocessing(["compute_tip_position"])
    inparams = nanite.model.model_hertz_paraboloidal.get_parameter_defaults()
    inparams["baseline"].vary = True
    inparams["contact_point"].set(1.8e-5)
    idnt.fit_model(
        model_key="hertz_para",
        params_initial=inparams,
        range_x=(0, 0),
        range_type="absolute",
        x_axis="tip position",
        y_axis="force",
        segment="approach",
        weight_cp=False,
    )
    pf = idnt.fit_properties["params_fitted"]
    return {
        "test": "tests/test_indent.py::test_fitting (first fit)",
        "E": pf["E"].value,
        "contact_point": pf["contact_point"].value,
        "expected_E": 14741.958242422093,
        "expected_contact_point": 1.8029310201193193e-05,
        "reproduced": bool(
            abs(pf["E"].value - 14741.958242422093) < 1
            and abs(pf["contact_point"].value - 1.8029310201193193e-05) < 1e-11
        ),
    }


# ---------------------------------------------------------------- Bruker
BRUKER = ["20200904_Egel4-Z1.0_00025.spm", "20200903_Egel2.0_00023.spm"]


def export_bruker(out_npz, fv_limit=None):
    """Run under the PROJECT's python: export curves via ehd_pipeline, and the project's
    own indentation fit of each (for comparison; the project is not a peer)"""
    import ehd_pipeline

    arrays = {}
    for fi, name in enumerate(BRUKER):
        curves = ehd_pipeline.load(str(DATA / name))
        arrays[f"f{fi}_n"] = np.array(len(curves))
        R = bruker_tip_radius(name) or R_DEFAULT
        for ci, c in enumerate(curves):
            col = c.columns
            pre = f"f{fi}_c{ci}_"
            arrays[pre + "height"] = np.asarray(col["height_piezo"])
            arrays[pre + "deflection"] = np.asarray(col["deflection"])
            arrays[pre + "segment"] = np.asarray(col["segment"])
            arrays[pre + "time"] = np.asarray(col["time"])
            arrays[pre + "k"] = np.array(c.metadata["spring_constant"])
            if fv_limit is None or ci < fv_limit:
                for key, val in project_fit(c, R).items():
                    arrays[pre + "project_" + key] = np.array(val)
    arrays["ehd_pipeline_version"] = np.array(getattr(ehd_pipeline, "__version__", "unknown"))
    np.savez_compressed(out_npz, **arrays)


PROJECT_KEYS = ("E", "E_stderr", "contact", "contact_raw", "contact_pre", "max_indentation")


def project_fit(curve, R):
    """The project's Hertz fit (default preprocessing, then
    ehd_pipeline.analysis.indentation.fit_indentation: contact free, profiled start,
    effective-variance weights, approach up to its maximum force).

    ``contact`` is the project's tip position (height + CORRECTED deflection: the baseline
    stage removes the offset and tilt); ``contact_raw`` the same point on nanite's axis
    (height + raw deflection), ``contact_pre`` the contact stage's estimate."""
    from ehd_pipeline.analysis.indentation import fit_indentation
    from ehd_pipeline.analysis.stages import run_pipeline

    nan = float("nan")
    out = dict.fromkeys(PROJECT_KEYS, nan)
    out["status"] = "not run"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            prep = run_pipeline(curve)
            fit = fit_indentation(prep, values={"radius": R, "poisson_ratio": NU})
        except Exception as exc:  # noqa: BLE001
            out["status"] = f"{type(exc).__name__}: {exc}"[:200]
            return out
    out["status"] = fit.status
    out["E"] = fit.youngs_modulus
    out["E_stderr"] = fit.report.stderr("youngs_modulus") or nan
    out["contact"] = fit.contact_position
    out["contact_pre"] = float(prep.contact.position)
    out["max_indentation"] = fit.max_indentation
    a = np.asarray(prep.approach, bool)
    tip = np.asarray(prep.tip_position)[a]
    raw = (np.asarray(curve.columns["height_piezo"]) + np.asarray(curve.columns["deflection"]))[a]
    j = int(np.argmin(np.abs(tip - fit.contact_position)))
    out["contact_raw"] = fit.contact_position + float(raw[j] - tip[j])
    return out


def bruker_indentation(npz, fi, ci, name):
    import nanite

    pre = f"f{fi}_c{ci}_"
    k = float(npz[pre + "k"])
    h = npz[pre + "height"]
    d = npz[pre + "deflection"]
    data = {
        "height (measured)": h,
        "force": k * d,
        "segment": npz[pre + "segment"].astype(int),
        "time": npz[pre + "time"],
    }
    md = {
        "spring constant": k,
        "path": pathlib.Path(name),
        "imaging mode": "force-distance",
        "enum": ci,
    }
    return nanite.Indentation(data=data, metadata=_clean_meta(md))


def bruker_tip_radius(name):
    """NanoScope header '\\Tip Radius: <nm>' (None if absent)"""
    with open(DATA / name, "rb") as fd:
        head = fd.read(80000).decode("latin-1")
    for line in head.splitlines():
        if line.startswith("\\Tip Radius:"):
            return float(line.split(":")[1]) * 1e-9
    return None


def pyfmlab_fit(zheight, vdeflection, k, R):
    """PyFMLab's doHertzFit with the PyFMLab GUI's default parameters"""
    from pyfmreader.utils.segment import Segment
    from pyfmrheo.routines.HertzFit import doHertzFit

    class _FDC:
        pass

    seg = Segment("peer", "0", "Approach")
    seg.zheight = np.array(zheight, dtype=float)
    seg.vdeflection = np.array(vdeflection, dtype=float)
    fdc = _FDC()
    fdc.extend_segments = [("0", seg)]
    pdict = dict(PYFMLAB_PARAMS, k=k, tip_param=R)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return doHertzFit(fdc, pdict)


PYFMLAB_PARAMS = {
    # PyFMGUI's defaults (pyfmgui/const.py, AnalysisParams/HertzFitParams)
    "curve_seg": "extend",
    "correct_tilt": False,
    "offset_type": "percentage",
    "min_offset": 0.0,
    "max_offset": 0.20,
    "poc_method": "RoV",
    "poc_win": 350e-9,
    "sigma": 0,
    "downsample_flag": False,
    "pts_downsample": 300,
    "contact_model": "paraboloid",
    "auto_init_E0": True,
    "E0": 1000,
    "d0": 0.0,
    "f0": 0.0,
    "slope": 0.0,
    "fit_line": False,
    "fit_range_type": "full",
    "min_ind": None,
    "max_ind": None,
    "min_force": None,
    "max_force": None,
    "poisson": 0.5,
}


def pyfmlab_record(zext, defl, k, R):
    """Fit with PyFMLab; contact point converted to nanite's coordinate.

    zext: PyFMLab's height (piezo extension, increasing towards the
    sample); nanite's tip position is then -(zext - defl) + const.  For
    curves from the project loader zext = -height_piezo, so the constant
    is 0 and cp_abs is directly comparable with nanite's.
    """
    from pyfmrheo.utils.force_curves import correct_offset, get_poc_RoV_method

    z = np.array(zext, float)
    d = np.array(defl, float)
    dz = z.max() - z.min()
    d_corr = correct_offset(z, d, z.min() + 0.2 * dz, z.min())
    rov = get_poc_RoV_method(z, d_corr, PYFMLAB_PARAMS["poc_win"])
    hm = pyfmlab_fit(z, d, k, R)
    # doHertzFit passes poc = [RoV height, 0] to get_force_vs_indentation: its
    # indentation is z - d - z_RoV, so the fitted contact is at z - d = z_RoV + delta0
    cp_ext = hm.delta0 + rov[0]
    return {
        "E": _f(hm.E0),
        "delta0": _f(hm.delta0),
        "f0": _f(hm.f0),
        "poc_RoV_z": _f(rov[0]),
        "poc_RoV_tip": _f(-(rov[0] - rov[1])),
        "contact_point_abs": _f(-cp_ext),
        "redchi": _f(hm.redchi),
        "Rsquared": _f(hm.Rsquared),
        "sse": _f(np.sum(hm.SE)),
        "n_fit": int(np.size(hm.SE)),
        "R": R,
        "nu": 0.5,
        "model": "paraboloid (Hertz)",
        "delta0_moved_from_RoV_init": bool(abs(hm.delta0) > 0),
    }


def pyfmlab_from_start(zext, defl, k, R, cp_start):
    """PyFMLab's HertzModel (as doHertzFit sets it up: offset-corrected deflection,
    indentation from the RoV point, paraboloid, least_squares) but with delta0 started at
    the contact ``cp_start`` (tip position, nanite's axis) instead of at the RoV point (0).
    doHertzFit itself cannot be given a start: it sets ``d0_init``, which HertzModel does
    not read (it reads ``delta0_init``)."""
    from pyfmrheo.models.hertz import HertzModel
    from pyfmrheo.utils.force_curves import correct_offset, get_poc_RoV_method

    z = np.array(zext, float)
    d = np.array(defl, float)
    dz = z.max() - z.min()
    d_corr = correct_offset(z, d, z.min() + 0.2 * dz, z.min())
    rov = get_poc_RoV_method(z, d_corr, PYFMLAB_PARAMS["poc_win"])
    hm = HertzModel(PYFMLAB_PARAMS["contact_model"], R)
    hm.delta0_init = -cp_start - rov[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        hm.fit(z - d_corr - rov[0], d_corr * k)
    return {
        "cp_start": _f(cp_start),
        "E": _f(hm.E0),
        "contact_point_abs": _f(-(hm.delta0 + rov[0])),
        "sse": _f(np.sum(hm.SE)),
    }


def run_bruker(project_python, with_pyfmlab=True, fv_limit=None):
    out = {"files": []}
    with tempfile.TemporaryDirectory() as tmp:
        npz_path = pathlib.Path(tmp) / "bruker.npz"
        env = dict(os.environ, PYTHONPATH=str(REPO))
        cmd = [
            project_python,
            str(pathlib.Path(__file__).resolve()),
            "--export-bruker",
            str(npz_path),
        ]
        if fv_limit:
            cmd += ["--fv-limit", str(fv_limit)]
        subprocess.run(cmd, check=True, env=env, cwd=str(REPO))
        npz = dict(np.load(npz_path, allow_pickle=False))
    out["exported_by"] = (
        f"ehd_pipeline.load (project loader), version {npz['ehd_pipeline_version']}"
    )
    for fi, name in enumerate(BRUKER):
        n = int(npz[f"f{fi}_n"])
        if fv_limit:
            n = min(n, fv_limit)
        R_hdr = bruker_tip_radius(name)
        R = R_hdr if R_hdr else R_DEFAULT
        fentry = {
            "file": name,
            "n_curves": n,
            "R_used": R,
            "R_source": (
                "NanoScope header '\\Tip Radius: 20' [nm]"
                if R_hdr
                else "default 10 um (header has no tip radius)"
            ),
            "hertz_para_note": "E scales exactly as R**-0.5 for "
            "hertz_para: E(R2) = E(R) * "
            "sqrt(R / R2)",
            "curves": [],
        }
        for ci in range(n):
            idnt = bruker_indentation(npz, fi, ci, name)
            crec = {"index": ci}
            # nanite, raw (test-style) and standard preprocessing
            for pre, label in [(RAW_PREPROC, "raw"), (STD_PREPROC, "standard")]:
                r = nanite_fit(idnt, "hertz_para", R, pre)
                crec[f"nanite_{label}"] = {
                    k: r[k]
                    for k in (
                        "E",
                        "E_stderr",
                        "contact_point_abs",
                        "baseline",
                        "chi_sqr",
                        "n_fit",
                        "cp_initial",
                        "tip_offset",
                    )
                }
            # nanite POC methods: contact estimate and E with cp fixed
            idnt.apply_preprocessing(["compute_tip_position", "correct_force_offset"])
            tip = np.array(idnt["tip position"])
            force = np.array(idnt["force"])
            from nanite import poc

            pocs = {}
            for meth in POC_NAMES:
                try:
                    idx = int(poc.compute_poc(force, meth))
                    cp = float(tip[idx])
                    rf = nanite_fit(
                        idnt,
                        "hertz_para",
                        R,
                        ["compute_tip_position", "correct_force_offset"],
                        cp_initial=cp,
                        cp_vary=False,
                        baseline_vary=False,
                    )
                    rv = nanite_fit(
                        idnt,
                        "hertz_para",
                        R,
                        ["compute_tip_position", "correct_force_offset"],
                        cp_initial=cp,
                        cp_vary=True,
                        baseline_vary=True,
                    )
                    pocs[meth] = {
                        "index": idx,
                        "cp": _f(cp),
                        "E_cp_fixed": rf["E"],
                        "E_cp_free": rv["E"],
                        "cp_free": rv["contact_point_abs"],
                    }
                except BaseException as exc:
                    pocs[meth] = {"error": f"{type(exc).__name__}: {exc}"}
            crec["nanite_poc"] = pocs
            # E with the contact held at a series of tip positions around nanite's own
            # (free) contact, and with the fit range cut at a depth past it
            cp_free = crec["nanite_raw"]["contact_point_abs"]
            crec["nanite_contact_scan"] = contact_scan(idnt, R, cp_free)
            crec["nanite_depth_scan"] = depth_scan(idnt, R, cp_free)
            pj = {
                key: _f(npz[f"f{fi}_c{ci}_project_{key}"])
                for key in PROJECT_KEYS
                if f"f{fi}_c{ci}_project_{key}" in npz
            }
            if pj:
                pj["status"] = str(npz[f"f{fi}_c{ci}_project_status"])
                crec["project"] = pj
            if with_pyfmlab:
                h = npz[f"f{fi}_c{ci}_height"]
                dfl = npz[f"f{fi}_c{ci}_deflection"]
                seg = npz[f"f{fi}_c{ci}_segment"]
                k = float(npz[f"f{fi}_c{ci}_k"])
                app = seg == 0
                pf = pyfmlab_record(-h[app], dfl[app], k, R)
                crec["pyfmlab_on_loader"] = pf
                pf["started_at_nanite_contact"] = pyfmlab_from_start(
                    -h[app], dfl[app], k, R, cp_free
                )
                # nanite's E with the contact fixed where PyFMLab puts it
                for key in ("poc_RoV_tip", "contact_point_abs"):
                    rf = nanite_fit(
                        idnt,
                        "hertz_para",
                        R,
                        ["compute_tip_position", "correct_force_offset"],
                        cp_initial=pf[key],
                        cp_vary=False,
                        baseline_vary=True,
                    )
                    pf[f"nanite_E_cp_fixed_at_{key}"] = rf["E"]
                    pf[f"nanite_chi_sqr_cp_fixed_at_{key}"] = rf["chi_sqr"]
            fentry["curves"].append(crec)
        fentry["summary"] = summarise(fentry["curves"])
        out["files"].append(fentry)
        print(f"{name}: {n} curve(s)", file=sys.stderr)
    if with_pyfmlab:
        out["pyfmlab_native"] = pyfmlab_native()
    return out


CONTACT_OFFSETS = (-100e-9, -50e-9, -25e-9, 0.0, 25e-9, 50e-9, 100e-9, 150e-9)
DEPTHS = (50e-9, 100e-9, 200e-9, 300e-9)
RAW_OFFSET = ["compute_tip_position", "correct_force_offset"]


def contact_scan(idnt, R, cp_free):
    """nanite hertz_para, contact held at cp_free + offset (positive: farther from the
    sample, i.e. an earlier contact), baseline free, whole approach"""
    out = []
    for off in CONTACT_OFFSETS:
        r = nanite_fit(idnt, "hertz_para", R, RAW_OFFSET, cp_initial=cp_free + off, cp_vary=False)
        out.append({"offset": off, "cp": _f(cp_free + off), "E": r["E"], "chi_sqr": r["chi_sqr"]})
    return out


def depth_scan(idnt, R, cp_free):
    """nanite hertz_para, contact free, fit range cut at tip position >= cp_free - depth
    (from the start of the approach to that depth past nanite's whole-approach contact)"""
    idnt.apply_preprocessing(RAW_OFFSET)
    seg = np.asarray(idnt["segment"])
    tip = np.asarray(idnt["tip position"])[seg == 0]
    out = []
    for depth in DEPTHS:
        r = nanite_fit(
            idnt, "hertz_para", R, RAW_OFFSET, cp_initial=cp_free, range_x=(cp_free - depth, 1.0)
        )
        out.append(
            {
                "max_depth": depth,
                "E": r["E"],
                "contact_point_abs": r["contact_point_abs"],
                "n_fit": r["n_fit"],
                # a contact outside the approach's tip positions is no contact (the
                # window ends before the force rises: E -> 0, the contact runs off)
                "contact_in_data": bool(
                    r["contact_point_abs"] is not None
                    and tip.min() <= r["contact_point_abs"] <= tip.max()
                ),
            }
        )
    return out


def summarise(curves):
    """Median and quartiles over the curves of a file (E [Pa], contact [m])"""
    picks = {
        "nanite_standard_E": lambda c: c["nanite_standard"]["E"],
        "nanite_standard_cp": lambda c: c["nanite_standard"]["contact_point_abs"],
        "nanite_raw_E": lambda c: c["nanite_raw"]["E"],
        "nanite_raw_cp": lambda c: c["nanite_raw"]["contact_point_abs"],
        "pyfmlab_E": lambda c: c["pyfmlab_on_loader"]["E"],
        "pyfmlab_cp": lambda c: c["pyfmlab_on_loader"]["contact_point_abs"],
        "pyfmlab_RoV_cp": lambda c: c["pyfmlab_on_loader"]["poc_RoV_tip"],
        "pyfmlab_sse": lambda c: c["pyfmlab_on_loader"]["sse"],
        "nanite_E_at_pyfmlab_cp": lambda c: c["pyfmlab_on_loader"][
            "nanite_E_cp_fixed_at_contact_point_abs"
        ],
        "pyfmlab_nanite_start_E": lambda c: c["pyfmlab_on_loader"]["started_at_nanite_contact"][
            "E"
        ],
        "pyfmlab_nanite_start_cp": lambda c: c["pyfmlab_on_loader"]["started_at_nanite_contact"][
            "contact_point_abs"
        ],
        "pyfmlab_nanite_start_sse": lambda c: c["pyfmlab_on_loader"]["started_at_nanite_contact"][
            "sse"
        ],
        "nanite_raw_sse": lambda c: c["nanite_raw"]["chi_sqr"],
        "project_E": lambda c: c["project"]["E"],
        "project_cp_raw": lambda c: c["project"]["contact_raw"],
        "E_ratio_nanite_over_pyfmlab": lambda c: (
            c["nanite_standard"]["E"] / c["pyfmlab_on_loader"]["E"]
        ),
        "cp_pyfmlab_minus_nanite": lambda c: (
            c["pyfmlab_on_loader"]["contact_point_abs"] - c["nanite_standard"]["contact_point_abs"]
        ),
        "cp_RoV_minus_nanite": lambda c: (
            c["pyfmlab_on_loader"]["poc_RoV_tip"] - c["nanite_standard"]["contact_point_abs"]
        ),
        "cp_project_minus_nanite": lambda c: (
            c["project"]["contact_raw"] - c["nanite_standard"]["contact_point_abs"]
        ),
    }
    out = {"n": len(curves)}
    for key, fn in picks.items():
        vals = []
        for c in curves:
            try:
                v = fn(c)
            except (KeyError, TypeError, ZeroDivisionError):
                continue
            if v is not None and math.isfinite(v):
                vals.append(v)
        if vals:
            q1, med, q3 = np.percentile(vals, [25, 50, 75])
            out[key] = {"median": _f(med), "q1": _f(q1), "q3": _f(q3), "n": len(vals)}
    ok = [c["project"]["status"] for c in curves if "project" in c]
    if ok:
        out["project_status"] = {s: ok.count(s) for s in sorted(set(ok))}
    return out


POC_NAMES = [
    "deviation_from_baseline",
    "fit_constant_line",
    "fit_constant_polynomial",
    "fit_line_polynomial",
    "frechet_direct_path",
    "gradient_zero_crossing",
]


def pyfmlab_native():
    """PyFMLab end to end: its own reader (pyfmreader) + doHertzFit"""
    from pyfmreader import loadfile

    res = {}
    for name in BRUKER:
        f = loadfile(str(DATA / name))
        md = f.filemetadata
        c = f.getcurve(0)
        c.preprocess_force_curve(md["defl_sens_nmbyV"] / 1e9, md["height_channel_key"])
        seg = c.extend_segments[0][1]
        d = np.array(seg.vdeflection)
        rise = float(np.mean(d[-10:]) - np.mean(d[:100]))
        R = bruker_tip_radius(name) or R_DEFAULT
        try:
            rec = pyfmlab_record(seg.zheight, d, md["spring_const_Nbym"], R)
        except Exception as exc:  # noqa: BLE001
            rec = {"error": f"{type(exc).__name__}: {exc}"}
        rec.update(
            {
                "curve": 0,
                "approach_deflection_rise_m": rise,
                "trigger_expected_rise_m": 1.2 * md["defl_sens_nmbyV"] * 1e-9,
                "contact_point_coordinate": "-(z - d) in PyFMReader's coordinate (z = 0 at the "
                "start of the approach, increasing); not the same "
                "origin as the loader-based values",
            }
        )
        if rise > 10 * 1.2 * md["defl_sens_nmbyV"] * 1e-9:
            rec["invalid"] = (
                "pyfmreader reads this force volume's deflection "
                f"{rise / (1.2 * md['defl_sens_nmbyV'] * 1e-9):.0f}x larger "
                "than the 1.2 V trigger allows (the 32-bit force-volume "
                "samples are scaled as if they were the single-curve "
                "encoding); E from PyFMLab's own reader is meaningless "
                "here"
            )
        res[name] = rec
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--export-bruker", help=argparse.SUPPRESS)
    ap.add_argument("--project-python", default="/work/main/.venv/bin/python")
    ap.add_argument("--out", default=str(REPO / "tests" / "data" / "peers"))
    ap.add_argument("--skip-bruker", action="store_true")
    ap.add_argument("--skip-files", action="store_true")
    ap.add_argument("--fv-limit", type=int, default=None)
    args = ap.parse_args()
    if args.export_bruker:
        export_bruker(args.export_bruker, args.fv_limit)
        return
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = (
        "/tmp/peer-venv/bin/python benchmarks/_peer_indentation.py " + " ".join(sys.argv[1:])
    ).strip()
    header = {
        "command": command,
        "versions": versions(),
        "data_dir": "../shared/data/afm (relative to repo root)",
        "coordinate": (
            "contact points in nanite's 'tip position' [m] = height "
            "+ force/k, height axis pointing away from the sample; "
            "contact_point is in the preprocessed axis (shifted by "
            "correct_tip_offset in the 'standard' config), "
            "contact_point_abs = contact_point + tip_offset is in the "
            "un-shifted axis"
        ),
        "configs": {
            "raw": "preprocessing [compute_tip_position] only "
            "(as in nanite's tests/test_indent.py); baseline "
            "free; initial cp = tip position at nanite's "
            "deviation_from_baseline POC",
            "standard": "preprocessing "
            + ", ".join(STD_PREPROC)
            + f" (correct_tip_offset method {POC_METHOD}"
            "); baseline free; initial cp 0",
        },
        "fit": "lmfit leastsq, weight_cp=False, full approach "
        "segment, nu=0.5; hertz_cone alpha=25 deg (nanite "
        "default)",
    }
    if not args.skip_files:
        res = {
            **header,
            "self_check": self_check_spot3(),
            "files": run_nanite_files(),
            "not_fitted": NOT_FITTED,
        }
        with open(out / "nanite_indentation.json", "w") as fd:
            json.dump(res, fd, indent=1, allow_nan=False)
            fd.write("\n")
    if not args.skip_bruker:
        res = {
            **header,
            "pyfmlab_params": PYFMLAB_PARAMS,
            **run_bruker(args.project_python, fv_limit=args.fv_limit),
        }
        with open(out / "bruker_peers.json", "w") as fd:
            json.dump(res, fd, indent=1, allow_nan=False)
            fd.write("\n")


if __name__ == "__main__":
    main()
