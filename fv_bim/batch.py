"""A day of captures in one run: the work behind ``fv batch``.

A site crew records a house: tens to hundreds of captures of its wall panels, each panel in
one to three views. :func:`run_batch` reads the manifest (:mod:`fv_bim.batch_manifest`),
checks every capture on local processes or a Dask cluster (:mod:`fv_bim.batch_check` runs on
the workers, which read the captures themselves), fuses each element's views
(:mod:`fv_bim.batch_fuse`) and writes one IFC where each checked element has one
``FV_AsBuiltDeviation``, with, when asked, the batch report JSON and the HTML index
(:mod:`fv_bim.batch_index`).

Inputs are identified by their bytes: a capture is hashed (SHA-256, read in blocks) with
its stakes, observations, the model, the elements asked for and the tolerance, and that key
names its result in the output folder's cache (``fv-batch-cache/``, the per-capture HTML
reports beside). A re-run skips the captures already done; the same capture listed twice
(even under two names) is checked once, its elements merged. A worker that dies while
checking a capture is replaced and the capture retried once, alone; a second death reports
the capture failed. Bad captures are reported with the others checked.

Exit statuses (:attr:`BatchResult.exit_status`): 0 every element passed, 1 some element did
not (FAIL, INCONCLUSIVE unless accepted, NOT_MEASURED) or some capture could not be checked,
2 nothing could be checked.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from collections.abc import Callable, Iterable
from pathlib import Path

from fv_vision.errors import FvError

from .batch_check import CaptureTask
from .batch_fuse import FusedElement, View, deviation_from_dict, fuse_views
from .batch_manifest import Manifest, read_manifest

__all__ = [
    "run_batch",
    "BatchResult",
    "CaptureResult",
    "CACHE_FOLDER",
    "CACHE_VERSION",
]

#: The cache's folder, beside the output IFC.
CACHE_FOLDER = "fv-batch-cache"
#: Part of every cache key: raised when what a cached result holds changes meaning.
CACHE_VERSION = 1
_SEVERITY = {"FAIL": 0, "INCONCLUSIVE": 1, "NOT_MEASURED": 2, "PASS": 3}


@dataclasses.dataclass(frozen=True)
class CaptureResult:
    """One manifest entry's outcome. status : "checked", "cached" (checked in an earlier
    run), "failed" or "duplicate" (of entry ``duplicate_of``). error : why it failed.
    elements : how many elements (assemblies and members) it checked. report : its HTML
    report's path, when written. skipped : elements it could not check and why."""

    index: int
    capture: str
    status: str
    key: str | None = None
    source: str | None = None
    error: str | None = None
    registration_rms: float | None = None
    elements: int = 0
    skipped: tuple[dict, ...] = ()
    report: str | None = None
    seconds: float = 0.0
    duplicate_of: int | None = None
    warnings: tuple[str, ...] = ()

    @property
    def failed(self) -> bool:
        return self.status == "failed"


@dataclasses.dataclass(frozen=True, eq=False)
class BatchResult:
    """A whole batch: the manifest, each entry's outcome, each element's fused result (the
    worst first: FAIL, INCONCLUSIVE, NOT_MEASURED, PASS, then by Hausdorff distance over
    tolerance) and the files written."""

    manifest: Manifest
    captures: tuple[CaptureResult, ...]
    elements: tuple[FusedElement, ...]
    written: tuple[str, ...] = ()

    def element(self, global_id: str) -> FusedElement:
        """The fused result of ``global_id``; :class:`FvError` when no capture checked it."""
        for element in self.elements:
            if element.global_id == global_id:
                return element
        raise FvError(f"{global_id}: no capture of the batch checked this element.")

    @property
    def failed_captures(self) -> tuple[CaptureResult, ...]:
        return tuple(c for c in self.captures if c.failed)

    def exit_status(self, *, accept_inconclusive: bool = False) -> int:
        """0, 1 or 2 as the module says."""
        from .check import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_PASSED

        if not self.elements:
            return EXIT_BAD_INPUT
        accepted = {"PASS", "INCONCLUSIVE"} if accept_inconclusive else {"PASS"}
        passed = all(e.deviation.verdict in accepted for e in self.elements)
        return EXIT_PASSED if passed and not self.failed_captures else EXIT_FAILED


def run_batch(
    manifest: str | os.PathLike | Manifest,
    *,
    out: str | os.PathLike,
    report: str | os.PathLike | None = None,
    html: str | os.PathLike | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool = True,
) -> BatchResult:
    """Check every capture of ``manifest`` and write the fused deviations into ``out`` (a new
    ``.ifc``), the report JSON to ``report`` and the HTML index to ``html`` when given — all of
    them or none. ``workers``: local processes (default: every core the process may use);
    ``scheduler``: "local" for a ``distributed.LocalCluster`` of ``workers`` processes, or a
    Dask scheduler's address (``tcp://host:8786``; its workers must read the manifest's
    paths). ``progress``: a progress bar on stderr. Nothing is written when none of the
    captures could be checked but the report and index, which say why.
    """
    from fv_vision.output import check_output_paths

    from .writeback import check_ifc_path

    manifest = manifest if isinstance(manifest, Manifest) else read_manifest(manifest)
    inputs = _inputs(manifest)
    outputs = [p for p in (out, report, html) if p]
    check_output_paths(outputs, inputs=inputs)
    check_ifc_path(out, inputs=inputs)
    if workers is not None and workers < 1:
        raise FvError(f"workers is {workers}; expected 1 or more.")
    cache = Path(out).parent / CACHE_FOLDER
    captures, tasks = _plan(manifest, cache, html=bool(html))
    done = _run(tasks, cache, workers=workers, scheduler=scheduler, progress=progress)
    captures = _settle(captures, done, cache, html=bool(html))
    elements = _fuse(captures, done)
    result = BatchResult(manifest, tuple(captures), tuple(elements))
    return _write(result, out=out, report=report, html=html, inputs=inputs)


# --- planning: keys, duplicates, the cache -------------------------------------------------


def _inputs(manifest: Manifest) -> tuple:
    paths = [manifest.path, manifest.model]
    for entry in manifest.entries:
        paths += [p for p in (entry.capture, entry.stakes, entry.obs) if p]
    return tuple(paths)


def _digest(path: Path | None, memo: dict) -> str | None:
    """SHA-256 of a file's bytes (read in blocks), or of a folder's files; None for no path.
    :class:`FvError` for a path that does not exist."""
    from .writeback import capture_source

    if path is None:
        return None
    if path not in memo:
        if not path.exists():
            raise FvError(f"{path}: does not exist.")
        memo[path] = capture_source(path).rpartition("sha256:")[2]
    return memo[path]


def _plan(manifest: Manifest, cache: Path, *, html: bool):
    """Each entry's outcome so far (failed for unreadable inputs, duplicate, or to run), and
    the tasks to run (those not in the cache)."""
    memo: dict = {}
    model_hash = _digest(manifest.model, memo)
    captures: list[CaptureResult] = []
    by_capture: dict[str, int] = {}  # capture hash -> the entry that checks it
    merged: dict[int, set | None] = {}
    for entry in manifest.entries:
        name = _name(entry.capture, manifest.path.parent)
        try:
            capture_hash = _digest(entry.capture, memo)
            for path in (entry.stakes, entry.obs):
                _digest(path, memo)
        except FvError as error:
            captures.append(CaptureResult(entry.index, name, "failed", error=str(error)))
            continue
        first = by_capture.get(capture_hash)
        if first is not None:
            captures.append(CaptureResult(entry.index, name, "duplicate", duplicate_of=first))
            wanted = merged[first]
            more = entry.elements
            merged[first] = None if wanted is None or more is None else wanted | set(more)
            continue
        by_capture[capture_hash] = entry.index
        merged[entry.index] = None if entry.elements is None else set(entry.elements)
        captures.append(CaptureResult(entry.index, name, "pending", source=capture_hash))
    tasks = []
    for i, result in enumerate(captures):
        if result.status != "pending":
            continue
        entry = manifest.entries[result.index]
        elements = merged[result.index]
        if elements is not None:
            elements = tuple(dict.fromkeys((*(entry.elements or ()), *sorted(elements))))
        key = _key(model_hash, result.source, entry, elements, manifest.tolerance, memo)
        captures[i] = dataclasses.replace(result, key=key)
        task = CaptureTask(
            key=key,
            model=str(manifest.model),
            capture=str(entry.capture),
            name=result.capture,
            stakes=None if entry.stakes is None else str(entry.stakes),
            obs=None if entry.obs is None else str(entry.obs),
            elements=elements,
            tolerance=manifest.tolerance,
            html=html,
        )
        if not _cached(cache, key, html=html):
            tasks.append(task)
    return captures, tasks


def _name(path: Path, folder: Path) -> str:
    """How the report names a capture: its path from the manifest's folder when inside it."""
    return str(path.relative_to(folder)) if path.is_relative_to(folder) else str(path)


def _key(model_hash, capture_hash, entry, elements, tolerance, memo) -> str:
    parts = {
        "version": CACHE_VERSION,
        "model": model_hash,
        "capture": capture_hash,
        "stakes": _digest(entry.stakes, memo),
        "obs": _digest(entry.obs, memo),
        "elements": None if elements is None else sorted(elements),
        "tolerance": tolerance,
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()[:32]


def _cached(cache: Path, key: str, *, html: bool) -> bool:
    """Whether the cache holds the capture's result (and its report, when one is wanted);
    failed captures are never cached, so a re-run tries them again."""
    return (cache / f"{key}.json").is_file() and (not html or (cache / f"{key}.html").is_file())


# --- running: local processes or Dask -------------------------------------------------------


def _run(tasks, cache: Path, *, workers, scheduler, progress) -> dict[str, dict]:
    """Run ``tasks``; every answer is written to the cache as it arrives (so an interrupted
    batch resumes where it stopped). Returns key -> answer for the tasks run."""
    from fv_vision.output import write_json, write_text

    done: dict[str, dict] = {}
    if not tasks:
        return done
    cache.mkdir(exist_ok=True)
    bar = _progress(len(tasks), enabled=progress)
    checked = failed = 0

    def finish(task: CaptureTask, answer: dict) -> None:
        nonlocal checked, failed
        page = answer.pop("html", None)
        if answer["status"] != "failed":
            if page is not None:
                write_text(cache / f"{task.key}.html", page)
            write_json(cache / f"{task.key}.json", answer)
        done[task.key] = answer
        checked += len(answer.get("elements", ()))
        failed += answer["status"] == "failed"
        bar.set_postfix(elements=checked, failed=failed, refresh=False)
        bar.update(1)

    try:
        if scheduler is None:
            _run_local(tasks, workers or _cores(), finish)
        else:
            _run_dask(tasks, scheduler, workers, finish)
    finally:
        bar.close()
    return done


def _progress(total: int, *, enabled: bool):
    from tqdm import tqdm

    return tqdm(
        total=total,
        disable=not enabled,
        unit="capture",
        desc="fv batch",
        dynamic_ncols=True,
        bar_format="{desc}: {n_fmt}/{total_fmt} captures |{bar}| {postfix} [{elapsed}<{remaining}]",
    )


def _cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()


def _run_local(tasks, workers: int, finish: Callable) -> None:
    """At most ``workers`` captures in flight, so that a worker's death names its suspects:
    the captures it may have been checking, each retried once alone."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    queue = list(tasks)
    suspects: list[CaptureTask] = []
    while queue:
        with ProcessPoolExecutor(max_workers=min(workers, len(queue))) as pool:
            running = {}
            broken = False
            while (queue or running) and not broken:
                while queue and len(running) < workers:
                    task = queue.pop(0)
                    running[pool.submit(_check_task(), task)] = task
                finished, _ = wait(running, return_when=FIRST_COMPLETED)
                for future in finished:
                    task = running.pop(future)
                    try:
                        finish(task, future.result())
                    except BrokenProcessPool:
                        suspects.append(task)
                        broken = True
            if broken:
                suspects += running.values()
    for task in suspects:
        with ProcessPoolExecutor(max_workers=1) as pool:
            try:
                answer = pool.submit(_check_task(), task).result()
            except BrokenProcessPool:
                answer = _died(task)
        finish(task, answer)


def _check_task():
    """The function the workers run (looked up at each submission)."""
    from . import batch_check

    return batch_check.check_task


def _died(task: CaptureTask) -> dict:
    return {
        "key": task.key,
        "capture": task.name,
        "status": "failed",
        "error": f"{task.name}: the worker checking it died twice (out of memory, or a crash "
        "in a library); the capture was not checked.",
    }


def _run_dask(tasks, scheduler: str, workers: int | None, finish: Callable) -> None:
    """Submit every capture to a Dask cluster: a ``LocalCluster`` for "local", else the
    scheduler at ``scheduler``. A task whose worker dies is retried once (the local cluster's
    ``allowed-failures``; a remote scheduler follows its own setting)."""
    import logging

    import dask
    from distributed import Client, LocalCluster, as_completed
    from distributed.scheduler import KilledWorker

    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        if scheduler == "local":
            cluster = LocalCluster(
                n_workers=workers or _cores(),
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
        else:
            if not scheduler.startswith(("tcp://", "tls://", "inproc://", "ws://", "wss://")):
                raise FvError(
                    f"--scheduler {scheduler!r}: expected 'local' or a Dask scheduler's address "
                    "such as tcp://HOST:8786."
                )
            cluster = None
            try:
                client = Client(scheduler, timeout="10s")
            except OSError as error:
                raise FvError(
                    f"--scheduler {scheduler}: cannot reach the Dask scheduler ({error})."
                ) from None
        try:
            by_future = {
                client.submit(_check_task(), task, key=f"fv-batch-{task.key}", pure=False): task
                for task in tasks
            }
            for future in as_completed(by_future):
                task = by_future[future]
                try:
                    answer = future.result()
                except KilledWorker:
                    answer = _died(task)
                finish(task, answer)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()


# --- settling: the answers, the fusion -------------------------------------------------------


def _settle(captures, done: dict, cache: Path, *, html: bool) -> list[CaptureResult]:
    settled = []
    for result in captures:
        if result.status != "pending":
            settled.append(result)
            continue
        answer = done.get(result.key)
        status = "checked"
        if answer is None:
            answer = json.loads((cache / f"{result.key}.json").read_text(encoding="utf-8"))
            done[result.key] = answer
            status = "cached"
        if answer["status"] == "failed":
            settled.append(dataclasses.replace(result, status="failed", error=answer["error"]))
            continue
        page = cache / f"{result.key}.html"
        settled.append(
            dataclasses.replace(
                result,
                status=status,
                registration_rms=answer["registration_rms"],
                elements=len(answer["elements"]),
                skipped=tuple(answer.get("skipped", ())),
                report=str(page) if html and page.is_file() else None,
                seconds=answer.get("seconds", 0.0),
                warnings=tuple(answer.get("warnings", ())),
            )
        )
    return settled


def _fuse(captures: Iterable[CaptureResult], done: dict) -> list[FusedElement]:
    views: dict[str, list] = {}
    identity: dict[str, dict] = {}
    for result in captures:
        if result.status not in ("checked", "cached"):
            continue
        for entry in done[result.key]["elements"]:
            deviation = deviation_from_dict(entry["deviation"])
            views.setdefault(entry["global_id"], []).append(View(result.capture, deviation))
            identity.setdefault(
                entry["global_id"],
                {k: entry[k] for k in ("global_id", "ifc_class", "name", "part_of")},
            )
    fused = [fuse_views(views[g], **identity[g]) for g in views]
    return sorted(fused, key=_worst_first)


def _worst_first(element: FusedElement):
    deviation = element.deviation
    ratio = deviation.hausdorff / deviation.tolerance if deviation.measured else 0.0
    return (_SEVERITY[deviation.verdict], -ratio, element.global_id)


# --- writing ------------------------------------------------------------------------------


def _write(result: BatchResult, *, out, report, html, inputs) -> BatchResult:
    import numpy as np

    from fv_vision.output import all_or_nothing

    from .batch_index import batch_report, render_index
    from .model import open_model
    from .results import ElementCheck
    from .writeback import write_deviations

    paths = [p for p in (out, report, html) if p]
    if not result.elements:  # nothing to write into the IFC: only what says why
        paths = [p for p in (report, html) if p]
    if not paths:
        return result
    written = tuple(str(p) for p in paths)
    result = dataclasses.replace(result, written=written)
    with all_or_nothing(paths, inputs=inputs) as temps:
        temps = iter(temps)
        if result.elements:
            model = open_model(result.manifest.model)
            empty = np.zeros((0, 3))
            checks = [
                ElementCheck(e.global_id, e.ifc_class, e.name, e.deviation, empty, empty)
                for e in result.elements
            ]
            write_deviations(model, checks, next(temps), inputs=inputs)
        if report:
            from fv_vision.output import write_json

            write_json(next(temps), batch_report(result), inputs=inputs)
        if html:
            from fv_vision.output import write_text

            write_text(next(temps), render_index(result, out=Path(html)), inputs=inputs)
    return result
