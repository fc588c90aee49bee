"""Mamdani fuzzy inference for the fuzzy-PID gain tuner (no ROS).

Paper, Section 4.2: inputs e and ec on the universe {-3..3}; outputs delta_kp,
delta_ki on {-0.3..0.3} and delta_kd on {-3..3}; seven sets NB..PB per variable,
z-shaped at the left end, s-shaped at the right end, triangles between.
Choices where the paper is silent (see docs/CONTROL.md):
- set centres at the integers -3..3 of the normalised universe; triangles reach
  zero at the neighbouring centres; the z-set falls from 1 at -3 to 0 at -2 and
  the s-set rises from 0 at 2 to 1 at 3 (the standard spline zmf/smf);
- AND = min, implication = min (clipping), aggregation = max, defuzzification =
  centroid over the output universe, computed by quadrature on a fine grid;
- inputs outside the universe saturate at its ends.

`exact_inference` is the reference; `CompiledSurface` tabulates it on a dense
grid once and evaluates all three outputs by bilinear interpolation in pure
Python, which is what the controller runs every sample.
"""

import math
import threading

import numpy as np
import numpy.typing as npt

from hammer_control.controller.fuzzy_rules import OUTPUT_NAMES, RULES

UNIVERSE_HALF_WIDTH = 3.0                 # normalised universe is [-3, 3]
OUTPUT_UNIVERSE_SCALE = (0.1, 0.1, 1.0)   # delta_kp, delta_ki on +-0.3; delta_kd on +-3
N_SETS = 7
EXACT_QUADRATURE_POINTS = 1201            # output-universe grid for the centroid

FloatArray = npt.NDArray[np.float64]


def zmf(x: npt.ArrayLike, a: float, b: float) -> FloatArray:
    """Spline z-shaped membership: 1 for x <= a, 0 for x >= b."""
    x = np.asarray(x, dtype=float)
    u = np.clip((x - a) / (b - a), 0.0, 1.0)
    return np.where(u <= 0.5, 1.0 - 2.0 * u * u, 2.0 * (1.0 - u) ** 2)


def smf(x: npt.ArrayLike, a: float, b: float) -> FloatArray:
    """Spline s-shaped membership: 0 for x <= a, 1 for x >= b."""
    return 1.0 - zmf(x, a, b)


def trimf(x: npt.ArrayLike, a: float, b: float, c: float) -> FloatArray:
    """Triangle with feet a, c and peak b."""
    x = np.asarray(x, dtype=float)
    return np.maximum(0.0, np.minimum((x - a) / (b - a), (c - x) / (c - b)))


def memberships(x: npt.ArrayLike) -> FloatArray:
    """Degrees of the seven sets NB..PB at normalised x (array -> shape (..., 7))."""
    x = np.clip(np.asarray(x, dtype=float), -UNIVERSE_HALF_WIDTH, UNIVERSE_HALF_WIDTH)
    sets = [zmf(x, -3.0, -2.0)]
    sets += [trimf(x, c - 1.0, c, c + 1.0) for c in (-2.0, -1.0, 0.0, 1.0, 2.0)]
    sets.append(smf(x, 2.0, 3.0))
    return np.stack(sets, axis=-1)


_Z_GRID = np.linspace(-UNIVERSE_HALF_WIDTH, UNIVERSE_HALF_WIDTH, EXACT_QUADRATURE_POINTS)
_MU_OUT = memberships(_Z_GRID).T            # (7, Z): output sets on the same shapes
_RULE_INDEX = np.array(RULES)               # (3, 7, 7) consequent label per cell
_TRAPZ_W = np.full(_Z_GRID.size, _Z_GRID[1] - _Z_GRID[0])   # trapezoid rule weights
_TRAPZ_W[[0, -1]] *= 0.5
_TRAPZ_WZ = _TRAPZ_W * _Z_GRID
# Where on the output grid each set is above zero: clipping and aggregating a set elsewhere
# changes nothing (min(w, 0) = 0 <= agg), so only these columns are worked (a third of the
# grid for a triangle).
_SUPPORT = [slice(int(np.flatnonzero(mu > 0.0)[0]), int(np.flatnonzero(mu > 0.0)[-1]) + 1) for mu in _MU_OUT]


def _label_strengths(fire_flat: FloatArray, output_k: int) -> FloatArray:
    """Firing strength of each consequent label: max over its rules of the rule strength."""
    labels = _RULE_INDEX[output_k].reshape(49)
    strengths = np.zeros((fire_flat.shape[0], N_SETS))
    for label in range(N_SETS):
        mask = labels == label
        if mask.any():
            strengths[:, label] = fire_flat[:, mask].max(axis=1)
    return strengths


_WORK = threading.local()  # per thread: callers on two threads never share the arrays


def _work_arrays(n: int) -> tuple[FloatArray, FloatArray]:
    """Two (n, Z) arrays, the aggregate zeroed, kept between calls: a fresh pair of that size
    is new memory each time, and its page faults cost more than the centroid's arithmetic
    (the table builds four times faster, to the same bits)."""
    pair = getattr(_WORK, "pair", None)
    if pair is None or pair[0].shape[0] != n:  # one size at a time: the table's chunks, a batch
        pair = _WORK.pair = (np.empty((n, _Z_GRID.size)), np.empty((n, _Z_GRID.size)))
    agg, clipped = pair
    agg.fill(0.0)
    return agg, clipped


def _centroid(strengths: FloatArray) -> FloatArray:
    """Centroid of max-aggregated, min-clipped output sets (normalised universe)."""
    n = strengths.shape[0]
    agg, clipped = _work_arrays(n)
    for label in range(N_SETS):
        w = strengths[:, label]
        if w.any():
            cols = _SUPPORT[label]
            np.minimum(w[:, None], _MU_OUT[label][None, cols], out=clipped[:, cols])
            np.maximum(agg[:, cols], clipped[:, cols], out=agg[:, cols])
    weights = agg @ _TRAPZ_W
    moments = agg @ _TRAPZ_WZ
    return moments / weights   # the sets cover the universe, so weights > 0 everywhere


def exact_inference(e_u: npt.ArrayLike, ec_u: npt.ArrayLike) -> FloatArray:
    """Reference Mamdani inference at normalised inputs (scalars or arrays).

    Returns an array (..., 3): delta_kp, delta_ki, delta_kd in their own universes.
    """
    e_arr = np.atleast_1d(np.asarray(e_u, dtype=float))
    ec_arr = np.atleast_1d(np.asarray(ec_u, dtype=float))
    e_arr, ec_arr = np.broadcast_arrays(e_arr, ec_arr)
    shape = e_arr.shape
    mu_e = memberships(e_arr.reshape(-1))
    mu_ec = memberships(ec_arr.reshape(-1))
    fire = np.minimum(mu_e[:, :, None], mu_ec[:, None, :]).reshape(-1, 49)   # AND = min
    out: FloatArray = np.empty((mu_e.shape[0], 3))
    for k in range(3):
        out[:, k] = _centroid(_label_strengths(fire, k)) * OUTPUT_UNIVERSE_SCALE[k]
    out = out.reshape(shape + (3,))
    return out[0] if np.ndim(e_u) == 0 and np.ndim(ec_u) == 0 else out


def default_axis(grid_step: float = 0.05, edge_step: float = 0.0125,
                 edge_width: float = 0.2) -> tuple[FloatArray, float]:
    """Grid nodes over [-3, 3]: uniform, refined within edge_width of both ends.

    Near the ends the z-/s-shaped sets carry little area, so a weakly fired
    neighbour moves the centroid a lot: the surface bends sharply there.
    """
    h = UNIVERSE_HALF_WIDTH
    inner = h - edge_width
    for step in (grid_step, edge_step):
        if step <= 0.0 or abs(round(edge_width / step) * step - edge_width) > 1e-9:
            raise ValueError(f"step {step} must divide the edge width {edge_width}")
    if abs(round(2 * inner / grid_step) * grid_step - 2 * inner) > 1e-9:
        raise ValueError(f"grid_step {grid_step} must divide the inner width {2 * inner}")
    n_edge = int(round(edge_width / edge_step))
    n_in = int(round(2 * inner / grid_step))
    left = -h + edge_step * np.arange(n_edge)
    middle = -inner + grid_step * np.arange(n_in)
    right = inner + edge_step * np.arange(n_edge + 1)
    return np.concatenate([left, middle, right]), edge_step


class CompiledSurface:
    """Exact inference tabulated on a grid over [-3, 3]^2, bilinear lookup.

    Every node lies on a multiple of `bin_step`, so a flat table maps each bin
    of that width to its grid cell in O(1).
    """

    def __init__(self, axis: tuple[npt.ArrayLike, float] | None = None, chunk: int = 250) -> None:
        """axis: (grid nodes, bin_step), default_axis() without."""
        axis_nodes: npt.ArrayLike
        if axis is None:
            axis_nodes, bin_step = default_axis()
        else:
            axis_nodes, bin_step = axis
        nodes = np.asarray(axis_nodes, dtype=float)
        n = nodes.size
        if n < 2 or np.any(np.diff(nodes) <= 0.0) or nodes[0] != -UNIVERSE_HALF_WIDTH \
                or abs(nodes[-1] - UNIVERSE_HALF_WIDTH) > 1e-9:
            raise ValueError("axis must increase strictly from -3 to 3")
        self.axis = nodes
        self.n = n
        ee, cc = np.meshgrid(nodes, nodes, indexing="ij")
        e_flat, c_flat = ee.reshape(-1), cc.reshape(-1)
        values = np.empty((e_flat.size, 3))
        for start in range(0, e_flat.size, chunk):
            sl = slice(start, start + chunk)
            values[sl] = exact_inference(e_flat[sl], c_flat[sl])
        self.table = values.reshape(n, n, 3)          # numpy copy for plots/tests
        # Pure-Python row-major list of 3-tuples: faster to index than numpy scalars.
        self._cells: list[tuple[float, ...]] = [tuple(v) for v in values.tolist()]
        n_bins = int(round(2.0 * UNIVERSE_HALF_WIDTH / bin_step))
        centres = -UNIVERSE_HALF_WIDTH + bin_step * (np.arange(n_bins) + 0.5)
        cell_of_bin = np.clip(np.searchsorted(nodes, centres) - 1, 0, n - 2)
        self._cell_of_bin = [int(i) for i in cell_of_bin]
        self._node = [float(x) for x in nodes]
        self._inv_width = [1.0 / float(w) for w in np.diff(nodes)]
        self._inv_bin = 1.0 / bin_step
        self._last_bin = n_bins - 1

    def evaluate(self, e_u: float, ec_u: float) -> tuple[float, float, float]:
        """(delta_kp, delta_ki, delta_kd) at normalised inputs; inputs saturate at +-3."""
        h = UNIVERSE_HALF_WIDTH
        if e_u > h:
            e_u = h
        elif not e_u >= -h:        # also catches NaN -> treated as the left end
            e_u = -h
        if ec_u > h:
            ec_u = h
        elif not ec_u >= -h:
            ec_u = -h
        bins = self._cell_of_bin
        last = self._last_bin
        bi = int((e_u + h) * self._inv_bin)
        bj = int((ec_u + h) * self._inv_bin)
        i = bins[bi if bi < last else last]
        j = bins[bj if bj < last else last]
        tx = (e_u - self._node[i]) * self._inv_width[i]
        ty = (ec_u - self._node[j]) * self._inv_width[j]
        n = self.n
        base = i * n + j
        cells = self._cells
        a = cells[base]
        b = cells[base + 1]
        c = cells[base + n]
        d = cells[base + n + 1]
        w00 = (1.0 - tx) * (1.0 - ty)
        w01 = (1.0 - tx) * ty
        w10 = tx * (1.0 - ty)
        w11 = tx * ty
        return (
            w00 * a[0] + w01 * b[0] + w10 * c[0] + w11 * d[0],
            w00 * a[1] + w01 * b[1] + w10 * c[1] + w11 * d[1],
            w00 * a[2] + w01 * b[2] + w10 * c[2] + w11 * d[2],
        )


_DEFAULT_SURFACE: CompiledSurface | None = None
_DEFAULT_SURFACE_LOCK = threading.Lock()


def default_surface() -> CompiledSurface:
    """The compiled surface at the default grid, built once per process (a caller while
    another thread builds it waits for that one)."""
    global _DEFAULT_SURFACE
    with _DEFAULT_SURFACE_LOCK:
        if _DEFAULT_SURFACE is None:
            _DEFAULT_SURFACE = CompiledSurface()
        return _DEFAULT_SURFACE


def prebuild_default_surface() -> threading.Thread:
    """Start building the default surface on a thread of its own: a node's process calls this
    before its start-up name check, whose waiting (discovery) then overlaps the build (numpy
    lets go of the GIL in its loops), and the node finds the surface built."""
    thread = threading.Thread(target=default_surface, name="fuzzy-surface", daemon=True)
    thread.start()
    return thread


class FuzzyGainTuner:
    """Maps physical e (m) and ec (m/s) to gain increments (Eq. 14: k = k' + delta k).

    quant_e_per_m, quant_ec_s_per_m: quantisation factors onto the universe [-3, 3].
    scale_kp, scale_ki, scale_kd: output scale factors from the fuzzy output
    universes to gain units.
    """

    def __init__(self, quant_e_per_m: float, quant_ec_s_per_m: float, scale_kp: float,
                 scale_ki: float, scale_kd: float, surface: CompiledSurface | None = None) -> None:
        self.surface = surface if surface is not None else default_surface()
        self.configure(quant_e_per_m, quant_ec_s_per_m, scale_kp, scale_ki, scale_kd)

    def configure(self, quant_e_per_m: float, quant_ec_s_per_m: float, scale_kp: float,
                  scale_ki: float, scale_kd: float) -> None:
        for name, value in (("quant_e_per_m", quant_e_per_m),
                            ("quant_ec_s_per_m", quant_ec_s_per_m),
                            ("scale_kp", scale_kp), ("scale_ki", scale_ki),
                            ("scale_kd", scale_kd)):
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be finite and >= 0, got {value}")
        self.quant_e_per_m = float(quant_e_per_m)
        self.quant_ec_s_per_m = float(quant_ec_s_per_m)
        self.scales = (float(scale_kp), float(scale_ki), float(scale_kd))

    def increments(self, e_m: float, ec_mps: float) -> tuple[float, float, float]:
        """(delta kp, delta ki, delta kd) in gain units."""
        d_kp, d_ki, d_kd = self.surface.evaluate(e_m * self.quant_e_per_m,
                                                 ec_mps * self.quant_ec_s_per_m)
        s = self.scales
        return d_kp * s[0], d_ki * s[1], d_kd * s[2]


__all__ = ["zmf", "smf", "trimf", "memberships", "exact_inference", "CompiledSurface",
           "default_surface", "FuzzyGainTuner", "OUTPUT_NAMES", "OUTPUT_UNIVERSE_SCALE"]
