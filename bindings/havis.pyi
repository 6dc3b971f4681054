"""Type stubs of the havis extension module (bindings/src/*.rs; keep in step)."""

import os
from typing import Literal, Mapping, Sequence, TypedDict

import numpy as np
import numpy.typing as npt

__version__: str

Mode = Literal["uncontrolled", "linear", "skyhook", "feedforward", "fxlms", "hybrid-paper", "hybrid", "hybrid-fixed"]
MODES: tuple[Mode, ...]
Variant = Literal["nominal", "drifted"]
Config = str | os.PathLike[str] | None

class Plant:
    """The 1-DOF isolator's parameters (havis_core::params::PlantParams), SI units."""

    def __init__(
        self,
        *,
        mass_kg: float = ...,
        spring_area_m2: float = ...,
        spring_count: float = ...,
        pressure_pa: float = ...,
        heat_ratio: float = ...,
        bellows_stiffness_n_per_m: float = ...,
        actuator_stiffness_n_per_m: float = ...,
        volume_m3: float = ...,
        damping_n_s_per_m: float = ...,
        force_constant_n_per_a: float = ...,
        resistance_ohm: float = ...,
        inductance_h: float = ...,
        voltage_limit_v: float = ...,
    ) -> None: ...
    @staticmethod
    def from_dict(d: Mapping[str, float]) -> Plant: ...
    @staticmethod
    def reference() -> Plant: ...
    def replace(self, **params: float) -> Plant: ...
    def drifted(self) -> Plant: ...
    def to_dict(self) -> dict[str, float]: ...
    @property
    def stiffness_n_per_m(self) -> float: ...
    @property
    def natural_frequency_hz(self) -> float: ...
    @property
    def damping_ratio(self) -> float: ...
    @property
    def cancelling_kpb(self) -> float: ...
    @property
    def mass_kg(self) -> float: ...
    @property
    def spring_area_m2(self) -> float: ...
    @property
    def spring_count(self) -> float: ...
    @property
    def pressure_pa(self) -> float: ...
    @property
    def heat_ratio(self) -> float: ...
    @property
    def bellows_stiffness_n_per_m(self) -> float: ...
    @property
    def actuator_stiffness_n_per_m(self) -> float: ...
    @property
    def volume_m3(self) -> float: ...
    @property
    def damping_n_s_per_m(self) -> float: ...
    @property
    def force_constant_n_per_a(self) -> float: ...
    @property
    def resistance_ohm(self) -> float: ...
    @property
    def inductance_h(self) -> float: ...
    @property
    def voltage_limit_v(self) -> float: ...

class AnalysisReport(TypedDict):
    loop: Literal["analog", "digital"]
    stable: bool
    poles: npt.NDArray[np.complex128]
    freq_hz: npt.NDArray[np.float64]
    transmissibility: npt.NDArray[np.float64]
    peak_hz: float
    peak_transmissibility: float
    gains: dict[str, float]

def analyze(
    gains: Mapping[str, float] | None = None,
    freq_hz: npt.ArrayLike | None = None,
    plant: Plant | None = None,
    loop: Literal["analog", "digital"] = "analog",
    fs: float = 2000.0,
) -> AnalysisReport: ...
def simulate(
    mode: Mode = "hybrid",
    freq_hz: float = 10.0,
    duration_s: float = 3.0,
    plant: Variant = "nominal",
    config: Config = None,
    freq_steps: Sequence[tuple[float, float]] | None = None,
    base_acceleration: npt.NDArray[np.float64] | None = None,
    fs_hz: float | None = None,
) -> dict[str, npt.NDArray[np.float64]]:
    """One closed-loop time trace as columns.

    Ctrl-C stops the run within 4096 samples and raises KeyboardInterrupt whose `partial`
    attribute is the same dict for the samples run so far (a prefix of the trace):
    `except KeyboardInterrupt as e: tr = e.partial` (in a notebook: `sys.last_value.partial`).
    """
def _simulate_bench(
    mode: Mode = "hybrid",
    freq_hz: float = 10.0,
    duration_s: float = 3.0,
    plant: Variant = "nominal",
    config: Config = None,
    freq_steps: Sequence[tuple[float, float]] | None = None,
) -> tuple[dict[str, npt.NDArray[np.float64]], float]: ...

class RatioSummary(TypedDict):
    max: float
    max_hz: float
    band_ratio: npt.NDArray[np.float64]

class SweepResult(TypedDict):
    freq_hz: npt.NDArray[np.float64]
    curves: dict[str, npt.NDArray[np.float64]]
    oracle: dict[str, npt.NDArray[np.float64]]
    oracle_ratio: dict[str, npt.NDArray[np.float64]]
    oracle_summary: dict[str, RatioSummary]
    fixed_ratio: dict[str, npt.NDArray[np.float64]]
    fixed_summary: dict[str, RatioSummary]
    ratio_bands_hz: list[list[float]]
    tuned_gains: dict[str, float] | None
    completed: bool
    points_done: int
    points_total: int
    steps: int
    oracle_points_done: int
    oracle_points_total: int
    oracle_steps: int
    oracle_notes: list[str]

def sweep(
    config: Config = None,
    form: Literal["continuous", "independent"] | None = None,
    modes: Sequence[Mode] | None = None,
    plants: Sequence[Variant] | None = None,
) -> SweepResult: ...
class EvalCurve(TypedDict):
    mode: str
    plant: str
    freq_hz: npt.NDArray[np.float64]
    h1_abs: npt.NDArray[np.float64]
    coherence: npt.NDArray[np.float64]
    payload_band_velocity_mps: npt.NDArray[np.float64]
    floor_band_velocity_mps: npt.NDArray[np.float64]
    max_h1: float
    max_h1_hz: float
    payload_rms_velocity_mps: float
    floor_rms_velocity_mps: float
    payload_class: str | None
    floor_class: str | None
    coil_rms_v: float
    faults: int
    saturated_fraction: float
    unresolved: str | None
    band_median_h1: npt.NDArray[np.float64]
    oracle_ratio: npt.NDArray[np.float64]
    fixed_ratio: npt.NDArray[np.float64]
    averages: int
    samples: int

class Evaluation(TypedDict):
    excitation: str
    fs_hz: float
    settle_s: float
    duration_s: float
    band_hz: npt.NDArray[np.float64]
    band_label_hz: npt.NDArray[np.float64]
    sensor_floor_band_velocity_mps: npt.NDArray[np.float64]
    complete: bool
    curves: list[EvalCurve]

def evaluate(
    config: Config = None,
    base_acceleration: npt.NDArray[np.float64] | None = None,
    fs_hz: float | None = None,
    modes: Sequence[Mode] | None = None,
    plants: Sequence[Variant] | None = None,
    duration_s: float | None = None,
) -> Evaluation:
    """Every mode on every plant under broadband base motion, as `havis evaluate`.

    Ctrl-C stops every run at its next sample and raises KeyboardInterrupt whose `partial`
    attribute is the Evaluation of the samples run ("complete" False, the references not
    run), as the CLI's evaluate.partial.json: `except KeyboardInterrupt as e: ev = e.partial`.
    """

class IdentifyParam(TypedDict):
    name: str
    value: float
    std: float
    ci95: tuple[float, float]
    source: Literal["fit", "known"]

class IdentifyBand(TypedDict):
    path: Literal["coil", "base", "current"]
    band_hz: tuple[float, float]
    error: float
    chi2_per_dof: float
    dof: int
    coherence: float
    misfit: bool

class IdentifyFit(TypedDict):
    k: float
    c: float
    alpha: float
    tau: float
    params: list[IdentifyParam]
    bands: list[IdentifyBand]
    coil_bins: list[int]
    periodic: bool
    chi2: float
    dof: int
    residual_variance: float
    evaluations: int
    termination: str
    determines: str
    e: float
    counter_emf: IdentifyCounterEmf | None

class IdentifyCounterEmf(TypedDict):
    delta_chi2: float
    shown: bool
    without_chi2: float

class IdentifyRoot(TypedDict):
    frequency_hz: float
    damping: float
    re_rad_s: float
    im_rad_s: float
    frequency_std_hz: float | None
    damping_std: float | None

class IdentifyOrderTrial(TypedDict):
    order: int
    den_degree: int
    chi2_per_dof: float
    worst_band_chi2_per_dof: float
    explained: bool

class IdentifyRational(TypedDict):
    """A rational fit G(s) = sum num[j] x^j / sum den[j] x^j, x = s / omega_scale_rad_s,
    of `order` mechanical poles (the coil path has one more, the coil's)."""

    path: Literal["coil", "base"]
    order: int
    rule: str
    num_degree: int
    den_degree: int
    omega_scale_rad_s: float
    num: list[float]
    den: list[float]
    poles: list[IdentifyRoot]
    zeros: list[IdentifyRoot]
    bands: list[IdentifyBand]
    chi2: float
    dof: int
    chi2_per_dof: float
    explained: bool
    tried: list[IdentifyOrderTrial]
    evaluations: int
    termination: str

class Identification(TypedDict):
    source: str
    samples: int
    rate_hz: float
    duration_s: float
    options: dict[str, object]
    frfs: dict[str, object]
    fit: IdentifyFit
    rational: list[IdentifyRational]
    warnings: list[str]
    plant: dict[str, float]
    toml: str

def identify(
    fs_hz: float,
    coil_v: npt.NDArray[np.float64],
    base_accel_mps2: npt.NDArray[np.float64],
    payload_accel_mps2: npt.NDArray[np.float64],
    coil_a: npt.NDArray[np.float64] | None = None,
    excitation_v: npt.NDArray[np.float64] | None = None,
    known: Mapping[str, float] | None = None,
    band_hz: tuple[float, float] | None = None,
    voltage: Literal["command", "held", "sampled"] = "command",
    base_input: bool = True,
    segment_len: int | None = None,
    rational_order: int | None = None,
    plant: Plant | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    counter_emf: bool = False,
) -> Identification: ...

def read_identify_record(
    path: str | os.PathLike[str],
    columns: str | None = None,
    channels: str | None = None,
    wav_full_scale: str | None = None,
    skip_s: float | None = None,
) -> dict[str, float | npt.NDArray[np.float64]]:
    """A record file (CSV, WAV, havis MCAP) as `havis identify --record` reads it:
    {"fs_hz": float, "coil_v", "base_accel_mps2", "payload_accel_mps2": float64 arrays,
    "coil_a", "excitation_v" where present}; pass them to `identify`."""

class RobustnessWorstRatio(TypedDict):
    index: int
    max_ratio: float
    at_hz: float
    ratio: npt.NDArray[np.float64]
    params: dict[str, float]

class RobustnessOracleRatio(TypedDict):
    index: npt.NDArray[np.int64]
    max_ratio: npt.NDArray[np.float64]
    quantiles: dict[str, float] | None
    worst: RobustnessWorstRatio | None
    nominal_max_ratio: float
    p5: npt.NDArray[np.float64] | None
    p50: npt.NDArray[np.float64] | None
    p95: npt.NDArray[np.float64] | None

class RobustnessOracle(TypedDict):
    mode: str
    counted: int
    nominal_transmissibility: npt.NDArray[np.float64]
    excluded: list[dict[str, object]]

class RobustnessMode(TypedDict):
    mode: Mode
    nominal_transmissibility: npt.NDArray[np.float64]
    nominal_max_t: float
    counted: int
    p5: npt.NDArray[np.float64] | None
    p50: npt.NDArray[np.float64] | None
    p95: npt.NDArray[np.float64] | None
    max_t_index: npt.NDArray[np.int64]
    max_t: npt.NDArray[np.float64]
    max_t_quantiles: dict[str, float] | None
    passed: int
    pass_fraction: float
    worst: dict[str, object] | None
    excluded: list[dict[str, object]]
    oracle_ratio: RobustnessOracleRatio | None

class RobustnessReport(TypedDict):
    """The content of robustness.json (havis_sim::robustness::RobustnessReport)."""

    seed: int
    first_index: int
    samples: int
    plants_done: int
    completed: bool
    form: Literal["continuous", "independent"]
    freq_hz: npt.NDArray[np.float64]
    spec_max_t: float
    spec_band_hz: npt.NDArray[np.float64]
    parameters: list[dict[str, object]]
    nominal: dict[str, float]
    modes: list[RobustnessMode]
    oracle: RobustnessOracle | None

def robustness(
    config: Config = None,
    samples: int | None = None,
    client: object | None = None,
    chunk_size: int | None = None,
    threads: int | None = None,
) -> RobustnessReport:
    """Monte Carlo over [uncertainty]; client: a dask.distributed.Client or None (local).

    Ctrl-C while it runs locally stops the plants in progress within milliseconds and
    raises KeyboardInterrupt whose `partial` attribute is the RobustnessReport of the plants
    that finished ("completed" False, "plants_done" their number, the nominal curve NaN
    where its run was cut): `except KeyboardInterrupt as e: r = e.partial` (in a notebook,
    after the cell stopped: `sys.last_value.partial`).
    """

def robustness_run(start: int, stop: int, config: Config = None, threads: int | None = None) -> bytes:
    """Plants start..stop: opaque per-plant results for robustness_aggregate (a Dask task)."""

def robustness_aggregate(
    config: Config, results: Sequence[bytes], samples: int | None = None
) -> RobustnessReport: ...
def family(
    config: Config = None,
    floors: int | None = None,
    classes: Sequence[str] | None = None,
    population: int | None = None,
    seed: int | None = None,
    levels_mps2: tuple[float, float] | None = None,
    modes: Sequence[Mode] | None = None,
    settle_s: float | None = None,
    duration_s: float | None = None,
    client: object | None = None,
) -> dict[str, object]:
    """The floor family (`havis family`): family.json's content; client: Dask or None."""

def family_run(floor: int, config: Config = None, options: str | None = None) -> bytes:
    """One floor's rows for family_report (a Dask task); options: JSON text."""

def family_report(config: Config, options: str, results: Sequence[bytes]) -> dict[str, object]: ...
def read_mcap(path: str | os.PathLike[str]) -> dict[str, object]:
    """topic -> {field: float64 array | list[str], "log_time_ns": uint64 array};
    plus "_metadata" (dict[str, dict[str, str]]) and "_complete" (bool)."""

class Mlp:
    """The controller's network (havis_core::nn::Mlp); sizes (70, 16) or (140, 32)."""

    def __init__(
        self,
        inputs: int = 70,
        hidden: int = 16,
        seed: int = 1,
        weight_max: float = 32.0,
        output_max: float = 20.0,
        learn_biases: bool = True,
    ) -> None: ...
    @property
    def inputs(self) -> int: ...
    @property
    def hidden(self) -> int: ...
    @property
    def params(self) -> int: ...
    @property
    def weight_max(self) -> float: ...
    @property
    def output_max(self) -> float: ...
    def weights(self) -> npt.NDArray[np.float32]: ...
    def set_weights(self, w: npt.ArrayLike) -> None: ...
    def forward(self, x: npt.ArrayLike) -> float: ...
    def forward_error_bound(self, x: npt.ArrayLike) -> float: ...
    def train_step(self, x: npt.ArrayLike, error: float, lr: float) -> float: ...
