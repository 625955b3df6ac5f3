"""Submit the plan to Dask, follow it, and turn the status records into an exit code.

Each task is one ``client.submit(run_task, task, *dependency_futures)``: Dask starts a
task only when its dependencies have finished, and hands their status records to it
(a task whose dependency failed fails at once, naming it). Keys carry a per-batch
token so that a shared, long-lived scheduler never returns a previous batch's result.
"""

from __future__ import annotations

import sys
import uuid

from .tasks import run_task

__all__ = ["run_batch", "batch_exit_code", "EXIT_BY_KIND"]

#: Exit code of a batch by the worst kind of failure (a bug wins over the environment, which
#: wins over bad input); a failed dependency takes the code of its cause.
EXIT_BY_KIND = {"bug": 1, "environment": 3, "input": 2, "empty": 4}
_ORDER = ("bug", "environment", "input", "empty")


def _lost(task: dict, exc: BaseException) -> dict:
    """Status record of a task whose worker died (memory limit, killed) or that Dask cancelled."""
    name = type(exc).__name__
    kind = "environment" if name in ("KilledWorker", "CancelledError", "CommClosedError") else "bug"
    msg = " ".join(str(exc).split())
    return {"key": task["key"], "sequence": task["sequence"], "step": task["step"], "camera": task["camera"],
            "status": "failed", "error": f"{name}: {msg}" if msg else name, "kind": kind, "reason": None,
            "seconds": 0.0, "cpu_s": 0.0, "summary": {}}


def run_batch(client, tasks: list[dict], force: bool = False, progress: bool = True,
              on_result=None) -> list[dict]:
    """Run every task on ``client``; return their status records in plan order.

    Parameters
    ----------
    client : distributed.Client
    tasks : list of dict, from :func:`pop3d.batch.plan.plan_tasks` (prerequisites first).
    force : bool, run every task even if its record is current.
    progress : bool, a tqdm bar over tasks on stderr (shown only on a terminal).
    on_result : callable(dict), optional, called with each status record as its task finishes.
    """
    from dask.distributed import as_completed
    from ..progress import progress_bar as tqdm  # only on a terminal

    token = uuid.uuid4().hex[:8]
    futures, by_future = {}, {}
    for t in tasks:
        spec = {**t, "force": bool(force)}
        fut = client.submit(run_task, spec, *[futures[d] for d in t["deps"]], key=f"pop3d-{token}-{t['key']}",
                            pure=False, retries=0)
        futures[t["key"]] = fut
        by_future[fut.key] = t
    results: dict[str, dict] = {}
    bar = tqdm(total=len(tasks), unit="task", desc="batch", file=sys.stderr, disable=None if progress else True)
    try:
        for fut in as_completed(list(futures.values())):
            task = by_future[fut.key]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker fails its task, not the batch
                res = _lost(task, exc)
            results[task["key"]] = res
            if on_result is not None:
                on_result(res)
            bar.update()
            bar.set_postfix_str(f"{task['key']} {res['status']}")
    except BaseException:
        client.cancel(list(futures.values()))
        raise
    finally:
        bar.close()
    return [_cause(results, results[t["key"]]) for t in tasks]


def _cause(results: dict, res: dict) -> dict:
    """A task failed by a lost dependency gets that dependency's kind (for the exit code)."""
    if res["status"] == "failed" and res.get("kind") == "dependency":
        dep, seen = res.get("blocked_by"), set()
        while dep in results and results[dep].get("kind") == "dependency" and dep not in seen:
            seen.add(dep)
            dep = results[dep].get("blocked_by")
        res = {**res, "cause": results.get(dep, {}).get("kind", "bug")}
    return res


def batch_exit_code(results: list[dict]) -> int:
    """0 when nothing failed; else the code of the worst root cause (see :data:`EXIT_BY_KIND`)."""
    kinds = {r.get("cause") or r.get("kind") for r in results if r["status"] == "failed"}
    for kind in _ORDER:
        if kind in kinds:
            return EXIT_BY_KIND[kind]
    return 1 if kinds else 0
