"""E-jet printer emulator: LPV droplet deposition with noise and model error.

Layer ``l`` deposits, for every droplet at pixel ``(m, n)`` with input
``f_l(m, n)`` (µm, from the pulse width by :mod:`silc_ros.model.calibration`), the
iteration-varying impulse response of Afkhami et al. Sec. 2

    h_l^{(m,n)} = h(g_{l-1})^{(m,n)} + Δh_l + Δh_rep,                      (eq. 1)
    Δg_l(x, y)  = Σ_{m,n} h_l^{(m,n)}(x - m, y - n) f_l(m, n)

on the periodic ``M x N`` grid (BCCB assumption, Altın et al. Sec. II-C).

- ``h(g)`` is linear parameter-varying in the topography printed so far:
  material spreads toward lower neighbours,
  ``h(g)^{(m,n)}(a,b) ∝ h0(a,b) exp(-κ ρ tanh((g(m+a, n+b) - g(m,n)) / ρ))``, normalised so
  that ``Σ_ab h(g)^{(m,n)}(a,b) = Σ_ab h0(a,b)`` (droplet volume conserved) and
  equal to ``h0`` on a flat surface; as the film flattens ``h(g_l) → h0``
  (Afkhami et al. Fig. 4c-d). ``κ`` is ``spreading_per_nm``; ``ρ``
  (``spreading_saturation_nm``) bounds the effect of tall steps, so a droplet
  on the edge of a µm-high pad shifts at most a factor ``e^{κρ}`` of its
  weight toward the drop instead of all of it (for height differences well
  below ``ρ`` the response is the linear ``exp(-κ Δg)``).
- ``Δh_l`` is white noise, mean 0 and variance ``noise_variance`` (0.2,
  Afkhami et al. Sec. 2) *relative to each nominal tap*: ``Δh_l(a,b) = ε(a,b) h0(a,b)``,
  ``ε ~ N(0, 0.2)`` drawn afresh each layer. With ``noise_mode="layer"`` (the
  default, Afkhami et al.'s one ``h_l`` per layer) one draw serves every droplet of the
  layer; with ``"droplet"`` every droplet gets its own draw (spatially varying
  kernel). With ``"interval"`` every droplet's kernel is drawn uniformly
  within the interval bounds ``h0 ± interval_halfwidth`` (nm/µm per tap,
  Altın et al. Sec. III-A: ``h̲ = h0 - aσ``, ``h̄ = h0 + aσ``), varying over space
  and iteration; ``noise_variance`` is then unused.
- ``Δh_rep = repetitive_error · h0`` (0.1, Afkhami et al. Sec. 2) is the same every layer.
  ``kernel_offset`` (nm/µm, the kernel's shape, default none) adds a
  repetitive error given tap by tap, the same for every droplet and layer: for
  example a vertex ``h0 ± aσ`` of Altın et al.'s interval set
  (:mod:`silc_ros.analysis.worst_vertex`).
- The AFM scan is the topography plus white measurement noise of
  ``scan_noise_nm`` standard deviation, returned as float32 nm.
- ``run_to_run=True`` is Altın et al.'s experiment (Sec. VII): every iteration
  prints one layer on a fresh substrate (the topography is reset to ``g_0``
  before each print), so ``layer`` counts iterations.
- The substrate ``g_0`` is a smooth pre-layer of cured ink with small,
  spatially correlated roughness (``substrate_roughness_nm``).

Heights are in nm above the substrate's mean plane. Randomness comes from
``numpy.random.default_rng([seed, layer, stream])`` (``[seed, layer, stream, build]`` for the
builds ``build >= 1`` of a campaign), so any layer can be reprinted bit for bit from the seed alone
(replay, restart).

:meth:`EjetPrinter.deposit` computes eq. (1) in row blocks with compiled loops
(:mod:`silc_ros.model.deposition`); :meth:`EjetPrinter.deposit_by_stack` is
the same computation in array form (a ``K x M x N`` stack of kernels, one
``np.roll`` per tap), the specification the fast path equals bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from .calibration import PulseCalibration
from .kernels import gaussian_kernel, kernel_offsets, validate_kernel

#: Largest grid the printer accepts (pixels); the per-droplet noise modes draw K grids of float64
#: per layer, the default one-draw-per-layer mode holds a few grids in all.
MAX_GRID_PIXELS = 4096 * 4096

NOISE_MODES = ("layer", "droplet", "interval")
_STREAM_SUBSTRATE, _STREAM_KERNEL, _STREAM_SCAN = 0, 1, 2


@dataclass(frozen=True, eq=False)
class PrinterConfig:
    """Parameters of the emulated printer (units in the names)."""

    rows: int = 100
    cols: int = 100
    pitch_um: float = 1.0          # metadata (scan pixel pitch); the model itself works in pixels
    kernel: np.ndarray = field(default_factory=gaussian_kernel)
    noise_variance: float = 0.2
    noise_mode: str = "layer"
    repetitive_error: float = 0.1
    spreading_per_nm: float = 0.004
    spreading_saturation_nm: float = 250.0
    substrate_roughness_nm: float = 15.0
    substrate_correlation_px: float = 3.0
    scan_noise_nm: float = 0.5
    interval_halfwidth: float = 0.0
    kernel_offset: np.ndarray | None = None
    run_to_run: bool = False
    calibration: PulseCalibration = field(default_factory=PulseCalibration)
    seed: int = 0
    build: int = 0                 # build index of a campaign (fresh substrate and noise; 0 = a lone job)

    def __post_init__(self) -> None:
        if isinstance(self.build, bool) or not isinstance(self.build, (int, np.integer)) or self.build < 0:
            raise ValueError(f"build must be an integer >= 0, got {self.build!r}")
        validate_kernel(self.kernel, "printer kernel h0")
        if self.rows < 1 or self.cols < 1:
            raise ValueError(f"grid must be at least 1x1, got {self.rows}x{self.cols}")
        if self.rows * self.cols > MAX_GRID_PIXELS:
            raise ValueError(f"grid {self.rows}x{self.cols} exceeds the limit of {MAX_GRID_PIXELS} pixels")
        if self.kernel.shape[0] > self.rows or self.kernel.shape[1] > self.cols:
            raise ValueError(f"kernel {self.kernel.shape} does not fit the {self.rows}x{self.cols} grid")
        if self.kernel_offset is not None:
            offset = np.asarray(self.kernel_offset, dtype=float)
            if offset.shape != np.shape(self.kernel) or not np.all(np.isfinite(offset)):
                raise ValueError(f"kernel_offset must be finite with the kernel's shape {np.shape(self.kernel)}, "
                                 f"got shape {offset.shape}")
            if np.sum(self.kernel) * (1.0 + self.repetitive_error) + offset.sum() <= 0:
                raise ValueError("kernel_offset leaves the printed kernel without a positive sum")
            object.__setattr__(self, "kernel_offset", offset)
        if self.noise_mode not in NOISE_MODES:
            raise ValueError(f"noise_mode must be one of {NOISE_MODES}, got {self.noise_mode!r}")
        for name in ("pitch_um", "noise_variance", "repetitive_error", "spreading_per_nm",
                     "substrate_roughness_nm", "substrate_correlation_px", "scan_noise_nm",
                     "interval_halfwidth", "spreading_saturation_nm"):
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0 or (name == "pitch_um" and value == 0):
                raise ValueError(f"{name} must be finite and nonnegative (pitch positive), got {value!r}")

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    def with_(self, **changes) -> "PrinterConfig":
        """Copy with some fields changed."""
        return replace(self, **changes)

    def as_dict(self) -> dict:
        return {"rows": self.rows, "cols": self.cols, "pitch_um": self.pitch_um,
                "kernel_nm_per_um": np.asarray(self.kernel).tolist(),
                "noise_variance": self.noise_variance, "noise_mode": self.noise_mode,
                "repetitive_error": self.repetitive_error, "spreading_per_nm": self.spreading_per_nm,
                "spreading_saturation_nm": self.spreading_saturation_nm,
                "substrate_roughness_nm": self.substrate_roughness_nm,
                "substrate_correlation_px": self.substrate_correlation_px,
                "scan_noise_nm": self.scan_noise_nm, "interval_halfwidth": self.interval_halfwidth,
                "kernel_offset_nm_per_um": None if self.kernel_offset is None else self.kernel_offset.tolist(),
                "run_to_run": self.run_to_run,
                "calibration": vars(self.calibration).copy(), "seed": self.seed,
                # only campaigns record a build: a lone job's configuration (and fingerprint) is unchanged
                **({"build": int(self.build)} if self.build else {})}


@dataclass(frozen=True)
class PrintedLayer:
    """What one printed layer reports (the scan is taken separately)."""

    layer: int
    model_uncertainty: float
    mean_increment_nm: float


def check_pulse_width_map(pulse_width_us: np.ndarray, shape: tuple[int, int],
                          calibration: PulseCalibration) -> np.ndarray:
    """Validate a commanded pulse-width map; return it as float64 or raise ``ValueError``."""
    arr = np.asarray(pulse_width_us)
    if arr.shape != tuple(shape):
        raise ValueError(f"pulse-width map has shape {arr.shape}, the printer grid is {tuple(shape)}")
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ValueError(f"pulse-width map must be real numbers, got dtype {arr.dtype}")
    arr = arr.astype(float)
    low, high = calibration.min_pulse_us, calibration.max_pulse_us
    if arr.size and arr.min() >= low and arr.max() <= high:      # (NaN fails both comparisons)
        return arr
    bad = ~np.isfinite(arr)
    if bad.any():
        raise ValueError(f"pulse-width map has {int(bad.sum())} NaN/Inf values")
    below, above = arr < low, arr > high
    if below.any() or above.any():
        raise ValueError(
            f"pulse widths outside the printer limits [{low}, {high}] µs: {int(below.sum())} below "
            f"(min {arr.min():.6g}), {int(above.sum())} above (max {arr.max():.6g})")
    return arr


class EjetPrinter:
    """Layer-by-layer e-jet printer emulator with AFM scan.

    Parameters
    ----------
    config : PrinterConfig
        Grid, kernel, noise, calibration and seed.
    """

    def __init__(self, config: PrinterConfig | None = None) -> None:
        self.config = config or PrinterConfig()
        self.kernel = np.asarray(self.config.kernel, dtype=float)
        self._offsets = kernel_offsets(self.kernel)
        self._taps = self.kernel.ravel()
        self._repetitive = self.config.repetitive_error * self._taps
        self._offset = None if self.config.kernel_offset is None else self.config.kernel_offset.ravel()
        # numba (about 0.4 s and 65 MB per process) only where a printer is built, not in every importer
        from .deposition import LpvDeposition, kernel_norm, warm_up
        warm_up()
        self._kernel_norm = kernel_norm(self._taps)
        self._deposition = LpvDeposition(self.kernel, self.config.shape, self.config.spreading_per_nm,
                                         self.config.spreading_saturation_nm)
        self.layer = 0
        self.substrate_nm = self._substrate()
        self.topography_nm = self.substrate_nm.copy()

    # -- randomness ---------------------------------------------------------------------------
    def _rng(self, layer: int, stream: int) -> np.random.Generator:
        # build 0 keeps the key of a lone job; later builds of a campaign draw afresh (substrate, noise, scan)
        build = [int(self.config.build)] if self.config.build else []
        return np.random.default_rng([self.config.seed, layer, stream, *build])

    def _substrate(self) -> np.ndarray:
        cfg = self.config
        if cfg.substrate_roughness_nm == 0:
            return np.zeros(cfg.shape)
        white = self._rng(0, _STREAM_SUBSTRATE).standard_normal(cfg.shape)
        import scipy.ndimage  # here, not at import: the controller and supervisor nodes never need it
        smooth = scipy.ndimage.gaussian_filter(white, cfg.substrate_correlation_px, mode="wrap")
        smooth -= smooth.mean()
        std = smooth.std()
        return smooth * (cfg.substrate_roughness_nm / std) if std > 0 else smooth

    # -- the model ----------------------------------------------------------------------------
    def _neighbour_stack(self, field_map: np.ndarray) -> np.ndarray:
        """``stack[k][m, n] = field_map[m + a_k, n + b_k]`` (periodic), sliced from one wrap-padded copy."""
        rows, cols = field_map.shape
        reach = max(max(abs(a), abs(b)) for a, b in self._offsets)
        padded = np.pad(field_map, reach, mode="wrap")
        stack = np.empty((len(self._offsets), rows, cols))
        for k, (a, b) in enumerate(self._offsets):
            stack[k] = padded[reach + a:reach + a + rows, reach + b:reach + b + cols]
        return stack

    def lpv_kernels(self, topography_nm: np.ndarray) -> np.ndarray:
        """Per-droplet kernels ``h(g)``, shape ``(K, M, N)``: tap ``k`` of the droplet at ``(m, n)``.

        ``h0 · exp(-κ ρ tanh((g(m+a, n+b) - g(m, n)) / ρ))`` normalised to the tap sum of ``h0``
        (computed in place in one ``K x M x N`` array; ``tanh`` and ``exp`` are the C library's, as in
        :class:`~silc_ros.model.deposition.LpvDeposition`, not numpy's CPU-dependent SIMD ufuncs).
        """
        from .deposition import exp_in_place, tanh_in_place
        kappa = self.config.spreading_per_nm
        taps = self._taps[:, None, None]
        if kappa == 0:
            return np.broadcast_to(taps, (len(self._taps),) + topography_nm.shape).copy()
        saturation = self.config.spreading_saturation_nm
        rise = self._neighbour_stack(topography_nm)
        rise -= topography_nm
        if saturation > 0:
            rise /= saturation
            tanh_in_place(rise.reshape(-1))
            rise *= saturation
        rise *= -kappa
        np.clip(rise, -50.0, 50.0, out=rise)
        exp_in_place(rise.reshape(-1))
        weights = rise
        weights *= taps
        weights *= self._taps.sum() / weights.sum(axis=0)
        return weights

    def model_uncertainty(self, kernels: np.ndarray) -> float:
        """Mean over droplets of ``‖h(g) - h0‖_F / ‖h0‖_F`` (Afkhami et al. 2022, Fig. 4d), both reductions in a
        fixed order (:func:`~silc_ros.model.deposition.fixed_order_mean`, ``kernel_norm``): the same bit for bit
        on every CPU."""
        from .deposition import fixed_order_mean
        deviation = kernels - self._taps[:, None, None]
        return float(fixed_order_mean(np.sqrt(np.sum(deviation ** 2, axis=0))) / self._kernel_norm)

    def _kernel_noise(self, layer: int) -> np.ndarray:
        cfg = self.config
        rng = self._rng(layer, _STREAM_KERNEL)
        if cfg.noise_mode == "interval":
            shape = (len(self._taps),) + cfg.shape
            return cfg.interval_halfwidth * rng.uniform(-1.0, 1.0, shape)
        shape = (len(self._taps), 1, 1) if cfg.noise_mode == "layer" else (len(self._taps),) + cfg.shape
        return np.sqrt(cfg.noise_variance) * rng.standard_normal(shape) * self._taps.reshape(-1, 1, 1)

    def layer_kernel(self, layer: int) -> np.ndarray:
        """The kernel layer ``layer`` prints with on a flat film, ``h0 + Δh_l + Δh_rep`` (+ ``kernel_offset``), nm/µm.

        The truth an identification is checked against (``noise_mode="layer"`` only: the other modes
        draw one kernel per droplet); the LPV spreading of eq. (1) is what the printed kernels add to it
        on a rough film.
        """
        if self.config.noise_mode != "layer":
            raise ValueError("one kernel per layer exists only with noise_mode='layer', "
                             f"not {self.config.noise_mode!r}")
        taps = self._taps + self._kernel_noise(layer)[:, 0, 0] + self._repetitive
        if self._offset is not None:
            taps = taps + self._offset
        return taps.reshape(self.kernel.shape)

    def deposit(self, input_um: np.ndarray, layer: int) -> tuple[np.ndarray, float]:
        """Height increment (nm) of printing ``input_um`` as layer ``layer`` on the current topography,
        and the model uncertainty of the layer's LPV kernels.

        The same numbers as ``Σ_k roll((lpv_kernels(g) + Δh_l + Δh_rep)_k f, o_k)`` with
        :meth:`model_uncertainty`, bit for bit, computed in row blocks by
        :class:`~silc_ros.model.deposition.LpvDeposition` (no ``K x M x N`` arrays in the default
        ``"layer"`` noise mode).
        """
        return self._deposition(self.topography_nm, input_um, self._kernel_noise(layer), self._repetitive,
                                self._offset)

    def deposit_by_stack(self, input_um: np.ndarray, layer: int) -> tuple[np.ndarray, float]:
        """:meth:`deposit` in its array form: the ``K x M x N`` stack of :meth:`lpv_kernels` and one
        ``np.roll`` per tap (eq. 1 as written).

        The specification :meth:`deposit` is tested against (``tests/test_plant.py``, bit for bit);
        4 to 13 times slower (100² to 1024²) and about ``3 K`` grids of float64 at its peak (620 MB at
        1024 × 1024; ``benchmarks/bench_plant.py``).
        """
        lpv = self.lpv_kernels(self.topography_nm)
        uncertainty = self.model_uncertainty(lpv)
        kernels = lpv + self._kernel_noise(layer) + self.config.repetitive_error * self._taps[:, None, None]
        if self.config.kernel_offset is not None:
            kernels += self.config.kernel_offset.reshape(-1, 1, 1)
        increment = np.zeros(self.config.shape)
        for (a, b), tap in zip(self._offsets, kernels):
            increment += np.roll(tap * input_um, (a, b), axis=(0, 1))
        return increment, uncertainty

    # -- the printer's interface ---------------------------------------------------------------
    def print_layer(self, pulse_width_us: np.ndarray) -> PrintedLayer:
        """Print the next layer with a pulse-width map (µs); raises ``ValueError`` on bad input.

        Nothing is printed when the map is refused.
        """
        cfg = self.config
        pulse = check_pulse_width_map(pulse_width_us, cfg.shape, cfg.calibration)
        layer = self.layer + 1
        if cfg.run_to_run:
            self.topography_nm = self.substrate_nm.copy()
        increment, uncertainty = self.deposit(cfg.calibration.input_um(pulse), layer)
        self.topography_nm = self.topography_nm + increment
        self.layer = layer
        return PrintedLayer(layer, uncertainty, float(increment.mean()))

    def scan(self) -> np.ndarray:
        """AFM scan of the current topography (float32, nm); reproducible per layer."""
        noise = self._rng(self.layer, _STREAM_SCAN).standard_normal(self.config.shape)
        noise *= self.config.scan_noise_nm
        noise += self.topography_nm
        return noise.astype(np.float32)

    def state(self) -> dict:
        """Durable state (for checkpoints): layer and topography."""
        return {"layer": self.layer, "topography_nm": self.topography_nm.copy()}

    def restore(self, layer: int, topography_nm: np.ndarray) -> None:
        """Restore a checkpointed state."""
        topography_nm = np.asarray(topography_nm, dtype=float)
        if topography_nm.shape != self.config.shape:
            raise ValueError(f"checkpoint topography {topography_nm.shape} does not match grid {self.config.shape}")
        self.layer = int(layer)
        self.topography_nm = topography_nm.copy()
