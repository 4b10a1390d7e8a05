"""The indentation components of the model registry (contact mechanics after contact).

Each component gives the force [N] of a rigid indenter pressed into the sample to the
depth ``-separation`` (the corrected separation ``D - zero_offset`` is negative in contact,
so ``zero_offset`` is the contact point in the separation frame of the data); points out
of contact give 0. Formulas: :mod:`ehd_pipeline.physics.contact_mechanics`.

Components (option ``sample``: ``half_space`` (default), ``bonded`` or ``not_bonded``: a
sample of ``sample_thickness`` on a rigid support, bonded to it or free to slide, with the
bottom-effect factor of Dimitriadis et al. 2002 (paraboloid, sphere) or Garcia & Garcia
2018 (cone, pyramid as its cone of equal area, flat punch; bonded, nu = 0.5 only)):

``hertz``          paraboloid of apex radius ``radius`` (Hertz)
``sneddon_sphere`` sphere of ``radius``, exact (Sneddon)
``cone``           cone of half opening angle ``half_angle`` (Sneddon)
``pyramid``        four-sided pyramid, ``half_angle`` axis to face (Bilodeau)
``flat_punch``     flat cylinder of ``radius`` (Boussinesq)
``jkr``            sphere with adhesion, ``work_of_adhesion`` (Johnson, Kendall & Roberts;
                   the displacement-controlled branch, for the retract)
``dmt``            sphere with adhesion, Hertz - 2 pi W R in contact (Derjaguin, Muller &
                   Toporov)
"""

from __future__ import annotations

import numpy as np

from ..physics import contact_mechanics as cm
from ._options import Option
from .models import ModelComponent, register_model

__all__ = ["INDENTATION_MODELS", "GEOMETRY_OF", "ADHESIVE_MODELS", "indentation_shape"]

#: Indentation component -> indenter geometry of :mod:`~ehd_pipeline.physics.contact_mechanics`.
GEOMETRY_OF = {
    "hertz": "paraboloid",
    "sneddon_sphere": "sphere",
    "cone": "cone",
    "pyramid": "pyramid",
    "flat_punch": "flat_punch",
    "jkr": "paraboloid",
    "dmt": "paraboloid",
}
#: The components with adhesion (work_of_adhesion), fitted to the retract.
ADHESIVE_MODELS = ("jkr", "dmt")
#: Every indentation component.
INDENTATION_MODELS = tuple(GEOMETRY_OF)

SAMPLES = ("half_space", "bonded", "not_bonded")


def _sample_option(model: str) -> Option:
    """The ``sample`` option: not bonded only where the literature gives it (paraboloid
    and sphere, Dimitriadis et al.)."""
    sphere = GEOMETRY_OF[model] in ("paraboloid", "sphere")
    return Option(
        "sample",
        "half_space",
        "",
        "the sample: a half-space, or a layer of sample_thickness bonded to"
        + (" (or free on)" if sphere else "")
        + " a rigid support (bottom-effect correction)",
        kind="str",
        choices=SAMPLES if sphere else SAMPLES[:2],
    )


def _shape_name(model: str) -> str:
    return cm.GEOMETRIES[GEOMETRY_OF[model]]


def indentation_shape(model: str, depth, params, sample: str = "half_space"):
    """The force [N] of ``model`` at ``depth`` [m] for the values ``params`` (SI; the
    modulus included), without adhesion; the shape times E when E = 1."""
    geom = GEOMETRY_OF[model]
    shape = float(params[_shape_name(model)])
    nu = float(params["poisson_ratio"])
    f = cm.indentation_force(geom, depth, float(params["youngs_modulus"]), nu, shape)
    if sample != "half_space":
        f = f * cm.bottom_effect_factor(
            geom, depth, float(params["sample_thickness"]), nu, shape, sample == "bonded"
        )
    return f


def _parameters(model):
    def names(sample="half_space"):
        out = ["youngs_modulus", "poisson_ratio", _shape_name(model)]
        if model in ADHESIVE_MODELS:
            out.append("work_of_adhesion")
        if sample != "half_space":
            out.append("sample_thickness")
        return tuple(out)

    return names


def _function(model):
    def force(inputs, p, sample="half_space"):
        depth = -np.asarray(inputs["separation"], float)
        if model == "jkr":
            if sample != "half_space":
                raise ValueError("jkr has no bottom-effect correction")
            return cm.jkr_force(
                depth, p["youngs_modulus"], p["poisson_ratio"], p["radius"], p["work_of_adhesion"]
            )
        if model == "dmt":
            f = indentation_shape("hertz", depth, p, sample)
            return np.where(
                depth >= 0, f + cm.dmt_pull_off_force(p["radius"], p["work_of_adhesion"]), 0.0
            )
        return indentation_shape(model, depth, p, sample)

    return force


_DOCS = {
    "hertz": "Hertz paraboloid (apex radius = radius)",
    "sneddon_sphere": "Sneddon's exact rigid sphere",
    "cone": "Sneddon's cone (half_angle = half opening angle)",
    "pyramid": "Bilodeau's four-sided pyramid (half_angle = axis-to-face angle)",
    "flat_punch": "flat cylindrical punch (radius = punch radius)",
    "jkr": "JKR adhesive sphere (retract, displacement-controlled branch)",
    "dmt": "DMT adhesive sphere (Hertz - 2 pi W R in contact)",
}

for _name in INDENTATION_MODELS:
    register_model(
        ModelComponent(
            _name,
            "indentation",
            _function(_name),
            _parameters(_name),
            ("separation",),
            (_sample_option(_name),) if _name != "jkr" else (),
            _DOCS[_name],
        )
    )
