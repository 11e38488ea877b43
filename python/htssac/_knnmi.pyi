"""Type stubs of the compiled extension ``htssac._knnmi`` (use :mod:`htssac.knnmi`)."""

from typing import Any

import numpy as np
import numpy.typing as npt

__version__: str

def mutual_info(
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    k: int = 3,
    algorithm: int = 1,
    normalize: bool = True,
    threads: int | None = None,
) -> float: ...
def conditional_mutual_info(
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    z: npt.NDArray[np.float64],
    k: int = 3,
    normalize: bool = True,
    threads: int | None = None,
) -> float: ...
def relevance(
    x: npt.NDArray[np.float64],
    r: npt.NDArray[np.float64],
    k: int = 3,
    algorithm: int = 1,
    normalize: bool = True,
    threads: int | None = None,
) -> npt.NDArray[np.float64]: ...
def change_rate(
    x: npt.NDArray[np.float64],
    r: npt.NDArray[np.float64],
    reference: int | None = None,
    k: int = 3,
    algorithm: int = 1,
    normalize: bool = True,
    threads: int | None = None,
) -> tuple[int, npt.NDArray[np.float64]]: ...
def delay_mi(
    x: npt.NDArray[np.float64],
    r: npt.NDArray[np.float64],
    max_delay: int,
    episode: npt.NDArray[np.int64] | None = None,
    k: int = 3,
    algorithm: int = 1,
    normalize: bool = True,
    threads: int | None = None,
) -> npt.NDArray[np.float64]: ...
def redundancy(
    x: npt.NDArray[np.float64],
    k: int = 3,
    algorithm: int = 1,
    normalize: bool = True,
    threads: int | None = None,
) -> npt.NDArray[np.float64]: ...
def select_json(
    x: npt.NDArray[np.float64],
    r: npt.NDArray[np.float64],
    names: list[str] | None = None,
    episode: npt.NDArray[np.int64] | None = None,
    max_delay: int = 10,
    thresholds: tuple[float, float, float, float] | None = None,
    auto: bool = False,
    alpha: float = 0.05,
    permutations: int = 100,
    seed: int = 0,
    theta_d: float | None = None,
    block_length: int | None = None,
    tiers: list[int] | None = None,
    k: int = 3,
    algorithm: int = 1,
    normalize: bool = True,
    threads: int | None = None,
) -> str: ...
def decide(
    relevance: npt.NDArray[np.float64],
    change_rate: npt.NDArray[np.float64],
    delay_mi: npt.NDArray[np.float64],
    redundancy: npt.NDArray[np.float64],
    reference: int,
    thresholds: tuple[float, float, float, float],
    tiers: list[int] | None = None,
) -> dict[str, list[Any]]: ...
def render_selection(selection_json: str) -> str: ...
def permutation_test(
    x: npt.NDArray[np.float64],
    y: npt.NDArray[np.float64],
    episode: npt.NDArray[np.int64] | None = None,
    permutations: int = 100,
    seed: int = 0,
    block_length: int = 1,
    k: int = 3,
    algorithm: int = 1,
    normalize: bool = True,
    threads: int | None = None,
) -> tuple[float, float, list[tuple[float, float]], npt.NDArray[np.float64]]: ...
def cli_main(argv: list[str]) -> int: ...
