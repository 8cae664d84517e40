"""What a build did: one report per part and per pair, and the summary of a whole build.

Items are reported as they finish (``graspdb.build.buildrun``); a build with failed items
raises :class:`graspdb.errors.BuildFailed` carrying its :class:`BuildSummary` once
everything else is written.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from graspdb.errors import BuildFailed
from graspdb.parts.repair import RepairReport


class Status(StrEnum):
    """What happened to an item of a build."""

    BUILT = "built"
    REBUILT = "rebuilt"  # replaced stored rows (new parameters, new geometry or --force)
    UNCHANGED = "unchanged"  # the stored rows have the same content hash: skipped
    FAILED = "failed"  # not written (``error`` says why)


@dataclass(frozen=True)
class BuildReport:
    """What happened to one part for one gripper (``gripper``: its name).

    also_rebuilt : the other grippers whose grasps were rebuilt with it (its mesh or part
    parameters changed, and its grasps of every gripper with them).
    """

    name: str
    status: Status
    n_grasps: int
    n_placements: int
    seconds: float
    repaired: tuple[str, ...] = ()
    timings: dict | None = None
    repair: RepairReport | None = None  # None when not built (nothing was loaded anew)
    error: str = ""  # why it failed
    gripper: str = ""
    also_rebuilt: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return self.name


@dataclass(frozen=True)
class PairReport:
    """What happened to one pair (A, B) at a relative pose, for a gripper (its name)."""

    part_a: str
    part_b: str
    status: Status
    accepted: int
    rejected: int
    seconds: float
    error: str = ""  # why it failed
    carried: bool = False  # rebuilt because one of its parts was (not asked for)
    gripper: str = ""
    contacts: tuple[str, ...] = ()  # what was taken as contact (CAD_CONTACT_TOL)

    @property
    def label(self) -> str:
        return f"{self.part_a}+{self.part_b}"


Report = BuildReport | PairReport


@dataclass(frozen=True)
class BuildSummary:
    """Every item's report: parts first, then pairs (in the order planned); then the
    disassembly graphs of graspdb-task/2 tasks (``sequence_build.DisassemblyReport``)."""

    reports: list[Report]
    disassemblies: list = field(default_factory=list)

    @property
    def failed(self) -> list[Report]:
        return [r for r in self.reports if r.status == Status.FAILED]

    @property
    def parts(self) -> list[BuildReport]:
        return [r for r in self.reports if isinstance(r, BuildReport)]

    @property
    def pairs(self) -> list[PairReport]:
        return [r for r in self.reports if isinstance(r, PairReport)]


def raise_failed(summary: BuildSummary) -> None:
    """BuildFailed naming the first failed items (and why the first failed), if any."""
    bad = summary.failed
    if not bad:
        return
    names = ", ".join([f"{bad[0].label} ({bad[0].error})"] + [r.label for r in bad[1:3]])
    more = f" and {len(bad) - 3} more" if len(bad) > 3 else ""
    raise BuildFailed(
        f"{len(bad)} of {len(summary.reports)} items failed: {names}{more}; the others are "
        "stored, and a rerun of the same command retries only what failed",
        summary,
    )
