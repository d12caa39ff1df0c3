"""What the verb modules share: exit codes, loading a scenario, run folders, summary lines.

Exit status of every command: :data:`EXIT_OK` 0 success, :data:`EXIT_FAIL` 1 the run finished but
did not converge / a check failed, :data:`EXIT_INVALID` 2 invalid input (scenario file or
arguments), :data:`EXIT_DATA_LOST` 3 data was lost (``recover``), :data:`EXIT_INTERRUPTED` 130
interrupted (Ctrl-C).
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from rpbc_dist.schemas.scenario import Scenario, ScenarioError, load_scenario

__all__ = [
    "EXIT_DATA_LOST",
    "EXIT_FAIL",
    "EXIT_INTERRUPTED",
    "EXIT_INVALID",
    "EXIT_OK",
    "SUMMARY_KEYS",
    "default_run_dir",
    "load_scenario_or_exit",
    "print_error",
    "print_loop_lines",
    "print_summary",
    "report_scenario_error",
]

EXIT_OK = 0
EXIT_FAIL = 1
EXIT_INVALID = 2
EXIT_DATA_LOST = 3
EXIT_INTERRUPTED = 130

#: the summary lines of ``sim``, ``run`` and ``analyze``, in this order
SUMMARY_KEYS = (
    "converged",
    "settling_time_s",
    "final_formation_error_m",
    "final_leader_error_m",
    "final_coop_speed_max",
    "passivity",
)


def report_scenario_error(path: str, err: ScenarioError) -> None:
    """Print one ``PATH: problem`` line per problem of ``err`` to stderr."""
    for line in err.problems:
        print(f"{path}: {line}", file=sys.stderr)


def load_scenario_or_exit(path: str) -> Scenario:
    """The scenario at ``path``; else its problems on stderr and ``SystemExit(EXIT_INVALID)``."""
    try:
        return load_scenario(path)
    except ScenarioError as err:
        report_scenario_error(path, err)
        raise SystemExit(EXIT_INVALID) from None


def print_error(command: str, message: object) -> None:
    """``rpbc-dist COMMAND: MESSAGE`` on stderr."""
    print(f"rpbc-dist {command}: {message}", file=sys.stderr)


def default_run_dir(s: Scenario, kind: str) -> Path:
    """``runs/<scenario name>-<kind>-<date>-<time>``: the output folder when ``-o`` is not given."""
    return Path("runs") / f"{s.name}-{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def print_summary(summary: dict, keys: tuple[str, ...] = SUMMARY_KEYS) -> None:
    """One ``key: json value`` line per summary key on stdout."""
    for k in keys:
        print(f"{k}: {json.dumps(summary.get(k))}")


def print_loop_lines(summary: dict, *, miss_fraction: bool = False) -> None:
    """One line per agent: control-loop lateness percentiles and deadline misses."""
    for name, lp in summary.get("loop", {}).items():
        print(
            f"agent {name}: lateness p50 {lp['lateness_p50_us']} us, p99 "
            f"{lp['lateness_p99_us']} us, misses {lp['misses']}"
            + (f" ({lp.get('miss_fraction')})" if miss_fraction else "")
        )
