"""The seed paper's published numbers that the report sets beside the measured ones.

Ratios are the neuromorphic time as a share of the conventional (full-frame) time, as the paper
states them: "reduced to 13.0 %" means the neuromorphic inference takes 0.130 of the time.
"""

from __future__ import annotations

from dataclasses import dataclass

PAPER = "Neuromorphic optical flow with a floating-gate synaptic transistor array (seed paper)"


def pct(x: float | None) -> str:
    """A ratio as the report prints it: '13.0 %', '—' for none."""
    return "—" if x is None else f"{100 * x:.1f} %"


@dataclass(frozen=True)
class SeedRatio:
    what: str
    engine: str  # the paper's engine name
    mean: float
    low: float | None = None
    high: float | None = None
    where: str = ""
    scene: str | None = None  # the built-in scene of the paper's scenario (inference ratios)

    def text(self) -> str:
        if self.low is None or self.high is None:
            return pct(self.mean)
        return f"{pct(self.mean)} ({pct(self.low)}–{pct(self.high)})"


#: Vehicle scenario, velocity inference (Fig. 4j), and UAV with Farneback (Fig. S12).
INFERENCE: tuple[SeedRatio, ...] = (
    SeedRatio("vehicle inference", "Farneback", 0.130, where="Fig. 4j", scene="vehicle"),
    SeedRatio("vehicle inference", "GMFlow", 0.372, where="Fig. 4j", scene="vehicle"),
    SeedRatio("vehicle inference", "RAFT", 0.196, where="Fig. 4j", scene="vehicle"),
    SeedRatio("UAV inference", "Farneback", 0.510, where="Fig. S12", scene="uav"),
)
#: Whole processing (inference and task) over every scenario and task, per engine (STable 3).
WHOLE_PROCESSING: tuple[SeedRatio, ...] = (
    SeedRatio("whole processing", "Farneback", 0.275, 0.125, 0.580, "STable 3"),
    SeedRatio("whole processing", "GMFlow", 0.206, 0.047, 0.367, "STable 3"),
    SeedRatio("whole processing", "RAFT", 0.291, 0.167, 0.533, "STable 3"),
)
#: Over all 33 task groups: ≈ 4× speed-up.
OVERALL = SeedRatio("whole processing, all 33 task groups", "all", 0.261, where="STable 3")

#: Our engine names -> the paper's engine they stand for (engines not here the paper did not run).
ENGINE_TO_PAPER: dict[str, str] = {"farneback": "Farneback", "raft": "RAFT", "gmflow": "GMFlow"}
PAPER_TO_ENGINE: dict[str, str] = {v: k for k, v in ENGINE_TO_PAPER.items()}


def paper_inference(scene: str, engine: str) -> SeedRatio | None:
    """The paper's inference ratio for this scene and engine, if it published one."""
    paper_engine = ENGINE_TO_PAPER.get(engine)
    return next((s for s in INFERENCE if s.engine == paper_engine and s.scene == scene), None)


def paper_whole(engine: str) -> SeedRatio | None:
    paper_engine = ENGINE_TO_PAPER.get(engine)
    return next((s for s in WHOLE_PROCESSING if s.engine == paper_engine), None)
