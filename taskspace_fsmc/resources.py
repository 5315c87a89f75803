"""Memory estimates checked before the work, so a run that cannot fit is refused at once.

The big allocations of the package are few and their sizes known in advance: a simulation
records (steps + 1) rows of its time series, a tuning run holds SAMBA's population x
population neighbour table and one model and one sampled reference per plant sample. Each
command estimates them from its settings and calls :func:`check_memory`, which refuses,
with the estimate and the limit, what exceeds the memory available (``MemAvailable`` of
/proc/meminfo, a cgroup's memory.max, the address-space rlimit, whichever is least) or the
limit set by :func:`set_memory_limit` (the command line's ``--max-memory``).

The estimates are upper bounds of the order of magnitude (copies included), not exact
counts: their job is to turn terabytes into an error message, not to pack memory tightly.
"""

from __future__ import annotations

import os
import re
import resource
from pathlib import Path

from taskspace_fsmc.errors import InvalidParameterError, ResourceLimitError

#: the most moving joints a URDF may have: a model's memory and time grow about with the
#: cube of its joint count (1,000 joints took 24 GB); humanoids have about 60
MAX_JOINTS = 100
#: the most control steps in one simulation (33 minutes simulated at 1 kHz)
MAX_STEPS = 2_000_000
#: bytes of one pinocchio Model plus Data of a small arm, measured about 0.2 MB; rounded up
MODEL_BYTES = 1 << 20
#: the estimated copies of a recorded series (kernel output, result arrays, metrics)
SERIES_COPIES = 3

_limit: int | None = None


def set_memory_limit(limit_bytes: int | None) -> None:
    """Refuse work estimated above ``limit_bytes`` (None: only what is available)."""
    global _limit
    _limit = limit_bytes


def parse_size(text: str) -> int:
    """Bytes from "512M", "2G", "1.5GB" or a plain number of bytes (binary prefixes)."""
    match = re.fullmatch(r"\s*([0-9]+(?:\.[0-9]+)?)\s*([kKmMgGtT]?)(i?[bB])?\s*", str(text))
    if not match:
        raise InvalidParameterError(
            f"--max-memory must be a size like 512M, 2G or 1.5G, got {text!r}")
    value = float(match.group(1)) * 1024 ** " KMGT".index((match.group(2) or " ").upper())
    if not 0 < value < 2 ** 62:
        raise InvalidParameterError(f"--max-memory must be > 0, got {text!r}")
    return int(value)


def available_memory() -> int | None:
    """Bytes this process may still allocate, as far as the system says; None if unknown."""
    candidates = []
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                candidates.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        text = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if text.isdigit():
            used = Path("/sys/fs/cgroup/memory.current").read_text().strip()
            candidates.append(int(text) - (int(used) if used.isdigit() else 0))
    except OSError:
        pass
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        candidates.append(soft - _address_space_used())
    return max(min(candidates), 0) if candidates else None


def _address_space_used() -> int:
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[0])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def limit() -> tuple[int | None, str]:
    """(bytes, where the figure comes from) of the limit work is checked against."""
    free = available_memory()
    if _limit is not None and (free is None or _limit <= free):
        return _limit, "--max-memory"
    return free, "the memory available"


def fmt(n: float) -> str:
    for unit, size in (("TB", 1 << 40), ("GB", 1 << 30), ("MB", 1 << 20), ("KB", 1 << 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} B"


def check_memory(estimate_bytes: float, what: str, hint: str) -> None:
    """Raise :class:`ResourceLimitError` if ``estimate_bytes`` exceeds the limit.

    Args:
        what: the work, with the settings that size it ("a simulation of 6e9 steps").
        hint: what the user can change ("raise --dt or shorten --duration").
    """
    bound, source = limit()
    if bound is not None and estimate_bytes > bound:
        raise ResourceLimitError(
            f"{what} would need about {fmt(estimate_bytes)} of memory, more than "
            f"{source} ({fmt(bound)}); {hint}")


def simulation_bytes(n_steps: int, nq: int, nv: int, n_axes: int) -> float:
    """The recorded series of a run: t, q, qd, 10 per-axis series, u, tau_null, 3 logs, R_d."""
    width = 1 + nq + 3 * nv + 10 * n_axes + 3 + 9
    return SERIES_COPIES * 8.0 * (n_steps + 1) * width


def check_simulation(duration_s: float, dt_s: float, nq: int, nv: int, n_axes: int) -> None:
    """Refuse a run of more than MAX_STEPS steps or whose series would not fit."""
    steps = duration_s / dt_s
    hint = "raise dt or shorten the duration"
    if steps > MAX_STEPS:
        raise ResourceLimitError(
            f"a simulation of {duration_s:g} s at dt = {dt_s:g} s has {steps:.3g} control "
            f"steps, more than the limit of {MAX_STEPS:,} per run; {hint}")
    check_memory(simulation_bytes(int(steps), nq, nv, n_axes),
                 f"a simulation of {int(steps):,} steps", hint)


def tuning_bytes(population: int, dim: int, samples: int, n_steps: int, n_axes: int) -> float:
    """SAMBA's neighbour table and swarm, and per plant sample a model and a reference."""
    swarm = 8.0 * population * population + 8.0 * 10 * population * dim
    plants = max(samples, 1)
    per_plant = MODEL_BYTES + 8.0 * (n_steps + 1) * (3 * n_axes + 9)
    batch = 8.0 * population * plants * 64  # metrics rows of a batch
    return swarm + plants * per_plant + batch


def check_tuning(population: int, dim: int, samples: int, n_steps: int, n_axes: int) -> None:
    check_memory(tuning_bytes(population, dim, samples, n_steps, n_axes),
                 f"a tuning run of population {population} over {max(samples, 1)} plant "
                 f"sample(s) of {n_steps:,} steps", "lower --population or --samples")
