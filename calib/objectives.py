"""The colour matrix judged as users judge it: the (weighted) mean CIEDE2000 over the chart's patches, and its minimum.

Both sides are linear Rec.709 RGB (D65), the render colour space. They become
CIELAB through `calib.calibrate.rec709_to_lab`, the report's own conversion:
D65 as white, at the luminance `reference_white` (Rec.709 Y in the target's
units), which is Lab's Y_n. `calibrate_chart` passes the rendered white patch's
luminance over that patch's reference Y under D65 (`_white_reference_y`, about
0.9), so the white sits at L* about 96 and the minimised numbers are the
report's. ΔE00 is colour-science's `delta_E(method="CIE 2000")`, as in the
report.

`unconstrained_optimum` is the same minimum over all nine entries of a 3x3:
what no white constraint would cost (the report's comparison).

The minimiser is scipy's BFGS over a matrix's free parameters from a given
start (the least-squares solution), with the gradient by central differences
taken in one batched evaluation and fixed options: no random starts, the same
inputs give the same matrix. (L-BFGS-B finds the same minima, but its compiled
code's BLAS calls made it 5-10x slower on a busy 2-core machine.)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# Central-difference step in the parameters (they are O(1): rows of a matrix on white-normalised colours).
GRADIENT_STEP = 1e-6
BFGS_OPTIONS = {"gtol": 1e-7, "maxiter": 1000}
# The smoothing of each stage, in ΔE00 (below a just-noticeable difference, then far below).
SMOOTHING = (0.1, 0.01, 0.001)


def reference_white_of(anchor_rgb, reference: str = "BabelColor Average") -> float:
    """Lab's white luminance when `anchor_rgb` (target RGB) is the chart's white patch: its Rec.709 Y over the
    reference white patch's Y under D65, as `calibrate_chart` scales its ΔE."""
    from calib.calibrate import _white_reference_y  # calibrate imports the solve: this module loads it when used
    from configuration.vocabulary import REC709_LUMINANCE

    return float(np.asarray(anchor_rgb, dtype=float) @ np.array(REC709_LUMINANCE)) / _white_reference_y(reference)


def delta_e_2000(calibrated_rgb, target_rgb, reference_white: float) -> np.ndarray:
    """CIEDE2000 between two `... x 3` arrays of linear Rec.709 RGB (broadcast), Lab white at `reference_white`."""
    import colour

    from calib.calibrate import rec709_to_lab

    return colour.delta_E(
        rec709_to_lab(calibrated_rgb, reference_white), rec709_to_lab(target_rgb, reference_white), method="CIE 2000"
    )


def mean_delta_e_2000(matrix, camera_rgb, target_rgb, reference_white: float, weights=None) -> float:
    """The weighted mean CIEDE2000 of `target = matrix @ camera` over N patches (N x 3 each)."""
    camera = np.asarray(camera_rgb, dtype=float)
    delta = delta_e_2000(camera @ np.asarray(matrix, dtype=float).T, target_rgb, reference_white)
    w = np.ones(len(camera)) if weights is None else np.asarray(weights, dtype=float)
    return float(delta @ w / w.sum())


def minimise_mean_delta_e(matrices_of: Callable[[np.ndarray], np.ndarray], start, camera_rgb, target_rgb,
                          reference_white: float, weights=None) -> np.ndarray:  # fmt: skip
    """The parameters p, from `start` (n), minimising the weighted mean CIEDE2000 of `matrices_of(p)` over
    the patches; `matrices_of` maps P x n parameters to P x 3 x 3 matrices. Never worse than `start`.

    A mean of ΔE's is kinked wherever one patch is matched exactly, and a minimiser that lands one there
    stalls (0.2 ΔE00 short on one of the benchmark's charts). So each stage of SMOOTHING minimises
    sqrt(ΔE^2 + eps^2) - eps (smooth; at most eps from ΔE), from the stage before; the stage whose
    parameters are best by the true mean is returned."""
    import colour
    from scipy.optimize import minimize

    from calib.calibrate import rec709_to_lab

    camera = np.asarray(camera_rgb, dtype=float)
    lab_target = rec709_to_lab(np.asarray(target_rgb, dtype=float), reference_white)
    w = np.ones(len(camera)) if weights is None else np.asarray(weights, dtype=float)
    w = w / w.sum()
    start = np.asarray(start, dtype=float)
    n = len(start)
    steps = GRADIENT_STEP * np.vstack([np.zeros(n), np.eye(n), -np.eye(n)])

    def delta_e(batch: np.ndarray) -> np.ndarray:  # P x n -> P x patches
        calibrated = np.einsum("pkc,nc->pnk", matrices_of(batch), camera)
        return colour.delta_E(rec709_to_lab(calibrated, reference_white), lab_target, method="CIE 2000")

    best, best_value = start, float(delta_e(start[None])[0] @ w)
    current = start
    for eps in SMOOTHING:

        def value_and_gradient(p: np.ndarray, eps: float = eps) -> tuple[float, np.ndarray]:
            values = (np.sqrt(delta_e(p + steps) ** 2 + eps**2) - eps) @ w
            return float(values[0]), (values[1 : n + 1] - values[n + 1 :]) / (2 * GRADIENT_STEP)

        found = minimize(value_and_gradient, current, jac=True, method="BFGS", options=BFGS_OPTIONS).x
        if not np.all(np.isfinite(found)):
            break
        value = float(delta_e(found[None])[0] @ w)
        if not np.isfinite(value):
            break
        current = found
        if value < best_value:
            best, best_value = found, value
    return best


def unconstrained_optimum(camera_rgb, target_rgb, reference_white: float, weights=None, *, starts=()) -> np.ndarray:
    """The 3x3 M (target = M @ camera) of least weighted mean CIEDE2000 over N patches (N x 3 each, linear,
    the target in Rec.709), with no constraint: what any 3x3 matrix can reach on them, to show what matching the
    white exactly costs. Lab white at `reference_white` (Rec.709 Y in the target's units).

    The minimiser starts from the best by mean ΔE00 of the unconstrained weighted least squares and the
    matrices `starts` (3 x 3 each: pass the white-exact one, and the result is never worse than it). Each
    side is divided by its channels' largest magnitude first, so the nine parameters are O(1) whatever the
    exposure (the gradient's step is absolute)."""
    camera = np.asarray(camera_rgb, dtype=float)
    target = np.asarray(target_rgb, dtype=float)
    w = np.ones(len(camera)) if weights is None else np.asarray(weights, dtype=float)
    scale_camera = np.maximum(np.abs(camera).max(axis=0), np.finfo(float).tiny)
    scale_target = np.maximum(np.abs(target).max(axis=0), np.finfo(float).tiny)

    def matrices_of(parameters: np.ndarray) -> np.ndarray:  # P x 9 -> P x 3 x 3, undoing the scaling
        return scale_target[:, None] * parameters.reshape(-1, 3, 3) / scale_camera

    sqrt_w = np.sqrt(w)[:, None]
    least_squares = np.linalg.lstsq(camera * sqrt_w, target * sqrt_w, rcond=None)[0].T
    candidates = [least_squares, *(np.asarray(m, dtype=float) for m in starts)]
    start = min(candidates, key=lambda m: np.nan_to_num(mean_delta_e_2000(m, camera, target, reference_white, w),
                                                        nan=np.inf))  # fmt: skip
    scaled = start * scale_camera / scale_target[:, None]
    found = minimise_mean_delta_e(matrices_of, scaled.ravel(), camera, target, reference_white, w)
    return matrices_of(found)[0]
