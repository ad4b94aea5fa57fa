"""Read-only listings: the controllers, their weights, the error statistics, the benchmark
results."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter, Depends

from app.sim.protocol import Runner
from app.web.deps import ApiCfg, cfg_of, runner_of
from app.web.schemas.info import ControllerOut, ResultsDir, WeightsOut
from app.web.schemas.metrics import MetricsOut
from drrl_core.controllers import controller_names, get_spec
from drrl_core.controllers.weights import split_shipped

RESULT_SUFFIXES = (".md", ".json", ".png", ".csv")

router = APIRouter()


def list_results(results_dir: Path) -> list[ResultsDir]:
    if not results_dir.is_dir():
        return []
    out = []
    for d in sorted(p for p in results_dir.iterdir() if p.is_dir() and not p.is_symlink()):
        files = sorted(
            f"{d.name}/{f.name}"
            for f in d.iterdir()
            if f.is_file() and not f.is_symlink() and f.suffix in RESULT_SUFFIXES
        )
        if files:
            mtime = max((results_dir / f).stat().st_mtime for f in files)
            out.append(ResultsDir(name=d.name, modified=mtime, files=files))
    return sorted(out, key=lambda r: -r.modified)


@router.get("/api/controllers", response_model=list[ControllerOut])
def get_controllers(runner: Runner = Depends(runner_of)) -> list[ControllerOut]:
    """Every registered controller; ``available`` is false (with the reason) for one that
    cannot be built here, such as a learned one whose weights file is missing or corrupt."""
    available = runner.refresh_controllers()
    out = []
    for n in controller_names():
        spec = get_spec(n)
        err = runner.unavailable.get(n)
        out.append(ControllerOut(name=n, description=spec.description,
                                 privileged=spec.privileged, available=err is None,
                                 error=err))  # fmt: skip
    for twin in (n for n in available if split_shipped(n)[1]):  # drrl serve --weights DIR
        spec = get_spec(split_shipped(twin)[0])
        out.append(ControllerOut(name=twin, description=f"{spec.description} (on the shipped "
                                 "weights, beside yours)", privileged=spec.privileged))  # fmt: skip
    return out


@router.get("/api/weights", response_model=WeightsOut, response_model_by_alias=True)
def get_weights(runner: Runner = Depends(runner_of)) -> WeightsOut:
    """The weight sets this server was given (the shipped one; ``drrl serve --weights DIR``'s
    too): the parts ``DIR`` holds replace the shipped ones, the rest stay shipped, and for each
    learned controller where each of its files comes from."""
    return WeightsOut.model_validate(runner.weights)


@router.get("/api/metrics", response_model=MetricsOut)
def get_metrics(runner: Runner = Depends(runner_of)) -> MetricsOut:
    """Error statistics over the last 10 s of simulated time, cost and resets."""
    return MetricsOut(**runner.metrics())


@router.get("/api/results", response_model=list[ResultsDir])
def get_results(cfg: ApiCfg = Depends(cfg_of)) -> list[ResultsDir]:
    """Benchmark result folders under ``/results/``, newest first."""
    return list_results(cfg.results_dir)
