"""Hanrahan–Krueger two-layer skin model: forward model, energy and per-pixel fit.

The report's comparison of HK against Lambertian photometric stereo (DESIGN.md
section 3), as pure numpy over N pixels and K lights. Modules:

- ``parameters``: the fixed skin parameter sets A and B, model and Fresnel options;
- ``chart``: the gradient chart of the normal, the report's spherical angles;
- ``model``: radiance ``L_r`` and its analytic derivatives;
- ``energy``: ``E = sum_k w_k (L_r,k - I_k)^2`` with gradient and Hessian;
- ``fit``: Newton's method with a line search, vectorised over pixels;
- ``summary``: pixel counts by sigma_q for the report's table;
- ``comparison``: both HK models against Lambertian, with the report's figures.
"""

from appliance.pipeline.hk.chart import gradients_from_normals, normals_from_gradients, spherical_angles
from appliance.pipeline.hk.comparison import ModelComparison, compare_models, rho_histograms
from appliance.pipeline.hk.energy import energy, energy_derivatives, lambertian_energy
from appliance.pipeline.hk.fit import FitStatus, HKFit, fit_hk
from appliance.pipeline.hk.model import equivalent_sigma_q, light_amplitude, radiance_jet, reflected_radiance, render
from appliance.pipeline.hk.parameters import (
    PARAMETER_SET_A,
    PARAMETER_SET_B,
    PARAMETER_SETS,
    Fresnel,
    Model,
    SkinParameters,
)
from appliance.pipeline.hk.summary import count_pixels_by_strength

__all__ = [
    "PARAMETER_SETS",
    "PARAMETER_SET_A",
    "PARAMETER_SET_B",
    "FitStatus",
    "Fresnel",
    "HKFit",
    "Model",
    "ModelComparison",
    "SkinParameters",
    "compare_models",
    "count_pixels_by_strength",
    "energy",
    "energy_derivatives",
    "equivalent_sigma_q",
    "fit_hk",
    "gradients_from_normals",
    "lambertian_energy",
    "light_amplitude",
    "normals_from_gradients",
    "radiance_jet",
    "reflected_radiance",
    "render",
    "rho_histograms",
    "spherical_angles",
]
