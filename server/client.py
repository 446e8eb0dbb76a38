"""A Python client for a running ``flexarm serve``: ``Lab("http://127.0.0.1:8000")``.

>>> with Lab("http://127.0.0.1:8000") as lab:          # doctest: +SKIP
...     run_id = lab.start("payload-change", mode="fast")
...     record = lab.wait(run_id)
...     data = lab.data(run_id)                         # dict of numpy arrays
...     lab.download(run_id, "run.mat")                 # or .mcap / .csv

Everything is plain HTTP (httpx); the token, where the server needs one, is read from the
argument, a file or ``FLEXARM_OPERATOR_TOKEN`` and is never printed, logged or shown by
``repr``. Every refused request raises :class:`LabError` with the HTTP status and the
server's message.
"""

from __future__ import annotations

import csv
import os
import time
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import httpx
import numpy as np
from tqdm import tqdm

if TYPE_CHECKING:
    import pandas

TOKEN_ENV = "FLEXARM_OPERATOR_TOKEN"
RUN_ENDED = {"finished", "stopped", "fault", "interrupted"}
JOB_ENDED = {"done", "failed", "cancelled"}
DOWNLOADS = {".mcap": "data.mcap", ".mat": "data.mat", ".csv": "data.csv"}



def _bar_off(progress: bool | None) -> bool | None:
    """tqdm's ``disable``: ``progress=None`` (the default) draws a bar only on a terminal, so a
    script's redirected stderr or a log gets no carriage-return flood."""
    return None if progress is None else not progress

class LabError(Exception):
    """A request the server refused (or could not be reached for).

    Attributes
    ----------
    status : int or None
        HTTP status, None when no answer came (connection refused, timeout).
    message : str
        The server's message: FastAPI's ``detail`` text, or the 422 list's ``msg`` items joined.
    detail : Any
        The server's ``detail`` as sent (None if the body was not JSON).
    """

    def __init__(self, status: int | None, message: str, *, detail: Any = None) -> None:
        super().__init__(f"{status}: {message}" if status is not None else message)
        self.status = status
        self.message = message
        self.detail = detail


def _message(response: httpx.Response) -> tuple[str, Any]:
    try:
        body = response.json()
    except ValueError:
        return response.text.strip() or response.reason_phrase, None
    detail = body.get("detail") if isinstance(body, dict) else body
    if isinstance(detail, list):
        msgs = [str(d.get("msg", d)) if isinstance(d, dict) else str(d) for d in detail]
        return "; ".join(msgs), detail
    return str(detail), detail


def _read_token(token: str | None, token_file: str | Path | None) -> str | None:
    if token is not None:
        return token
    if token_file is not None:
        return Path(token_file).read_text(encoding="utf-8").strip()
    return os.environ.get(TOKEN_ENV) or None


def _nested(changes: Mapping[str, Any]) -> dict[str, Any]:
    """Nested parameters from nested ones or dotted keys (``"plant.tip_mass"``)."""
    out: dict[str, Any] = {}
    for key, value in changes.items():
        group, dot, name = key.partition(".")
        if dot:
            out.setdefault(group, {})[name] = value
        else:
            out.setdefault(key, {}).update(value)
    return out


class Lab:
    """One flexarm server.

    Parameters
    ----------
    url : str
        Base URL of ``flexarm serve``, e.g. ``http://127.0.0.1:8000``.
    token : str, optional
        The operator token (needed for state-changing requests when the server has one).
    token_file : str or Path, optional
        A file holding the token (used if ``token`` is not given); else ``FLEXARM_OPERATOR_TOKEN``.
    timeout_s : float
        Timeout of each request [s].
    transport : httpx.BaseTransport, optional
        For tests (e.g. ``httpx.MockTransport``).
    """

    def __init__(self, url: str = "http://127.0.0.1:8000", *, token: str | None = None,
                 token_file: str | Path | None = None, timeout_s: float = 30.0,
                 transport: httpx.BaseTransport | None = None) -> None:
        self.url = url.rstrip("/")
        secret = _read_token(token, token_file)
        self.has_token = secret is not None
        headers = {"Authorization": f"Bearer {secret}"} if secret is not None else {}
        self._http = httpx.Client(base_url=self.url, timeout=timeout_s, headers=headers, transport=transport)

    def __repr__(self) -> str:
        return f"Lab({self.url!r}, token={'<set>' if self.has_token else None})"

    def __enter__(self) -> Lab:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Close the connection pool."""
        self._http.close()

    # ---- plumbing ----
    def _request(self, method: str, path: str, **kw: Any) -> httpx.Response:
        try:
            response = self._http.request(method, path, **kw)
        except httpx.TransportError as exc:
            raise LabError(None, f"{method} {self.url}{path}: {type(exc).__name__}: {exc}") from None
        if response.status_code >= 400:
            message, detail = _message(response)
            raise LabError(response.status_code, message, detail=detail)
        return response

    def _json(self, method: str, path: str, **kw: Any) -> Any:
        return self._request(method, path, **kw).json()

    # ---- state and parameters ----
    def health(self) -> dict[str, Any]:
        """``GET /api/health``: is the loop alive, its pid."""
        result: dict[str, Any] = self._json("GET", "/api/health")
        return result

    def state(self) -> dict[str, Any]:
        """``GET /api/state``: phase, run id, the latest sample's signals (SI units), timing."""
        result: dict[str, Any] = self._json("GET", "/api/state")
        return result

    def params(self) -> dict[str, Any]:
        """The parameters the next run starts with (nested by group)."""
        result: dict[str, Any] = self._json("GET", "/api/params")
        return result

    def set_params(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        """Change parameters (``{"plant": {"tip_mass": 0.03}}`` or ``{"plant.tip_mass": 0.03}``).

        During a run they reach the loop at the next sample and are logged. Returns the new
        parameters; a bad key or value raises LabError 422 naming it and its range.
        """
        result: dict[str, Any] = self._json("PATCH", "/api/params", json=_nested(changes))
        return result

    # ---- runs ----
    def start(self, scenario: str | None = None, *, mode: str = "realtime", params: Mapping[str, Any] | None = None,
              duration_s: float | None = None, seed: int = 0) -> str:
        """Start a run; returns its id.

        Parameters
        ----------
        scenario : str, optional
            A preset of ``GET /api/scenarios``; default: the current parameters.
        mode : {"realtime", "fast"}
            Paced to the wall clock, or as fast as the machine allows.
        params : mapping, optional
            Overrides, nested or dotted keys.
        duration_s : float, optional
            Run length [s].
        seed : int
            Seed of the simulated arm's sensor noise.
        """
        body: dict[str, Any] = {"mode": mode, "seed": seed}
        if scenario is not None:
            body["scenario"] = scenario
        if params:
            body["params"] = _nested(params)
        if duration_s is not None:
            body["duration_s"] = duration_s
        run_id: str = self._json("POST", "/api/run/start", json=body)["run_id"]
        return run_id

    def wait(self, run_id: str | None = None, *, timeout_s: float | None = None, poll_s: float = 0.2,
             progress: bool | None = None) -> dict[str, Any]:
        """Wait until ``run_id`` (default: the current run) has ended; returns its record.

        A tqdm bar shows the run time [s] against the duration (``progress``: None draws it only on a
        terminal). Raises LabError (status None)
        after ``timeout_s`` without an end.
        """
        run_id = run_id or self.state().get("run_id")
        if not run_id:
            raise LabError(None, "no run to wait for: start one first")
        record = self.record(run_id)
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        with tqdm(total=float(record.get("duration") or 0.0), unit="s", desc=run_id, disable=_bar_off(progress),
                  bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s") as bar:
            while record.get("status") not in RUN_ENDED:
                if deadline is not None and time.monotonic() > deadline:
                    raise LabError(None, f"run {run_id} still {record.get('status')} after {timeout_s} s")
                time.sleep(poll_s)
                state = self.state()
                if state.get("run_id") == run_id and isinstance(state.get("t"), (int, float)):
                    bar.n = min(float(state["t"]), bar.total or float(state["t"]))
                    bar.refresh()
                record = self.record(run_id)
            bar.n = bar.total
            bar.refresh()
        return record

    def run(self, scenario: str | None = None, **kw: Any) -> dict[str, Any]:
        """:meth:`start` then :meth:`wait` (``progress``/``timeout_s`` go to wait); returns the record."""
        wait_kw = {k: kw.pop(k) for k in ("progress", "timeout_s", "poll_s") if k in kw}
        return self.wait(self.start(scenario, **kw), **wait_kw)

    def stop(self) -> dict[str, Any]:
        """End the run now (recorded as stopped)."""
        return self._command("stop")

    def estop(self) -> dict[str, Any]:
        """Emergency stop, accepted in every phase: 0 V at once, phase fault until :meth:`reset`.

        The answer's ``backend_driven`` is False when no backend was open (idle, or a dead loop)."""
        return self._command("estop")

    def reset(self) -> dict[str, Any]:
        """Back to idle, clearing a fault."""
        return self._command("reset")

    def reidentify(self) -> dict[str, Any]:
        """Restart the omega0 identification at the next sample."""
        return self._command("reidentify")

    def payload(self, tip_mass_kg: float) -> dict[str, Any]:
        """Change the tip mass [kg] at the next sample (simulated arm)."""
        return self._command("payload", json={"tip_mass_kg": tip_mass_kg})

    def _command(self, name: str, **kw: Any) -> dict[str, Any]:
        result: dict[str, Any] = self._json("POST", f"/api/run/{name}", **kw)
        return result

    # ---- records ----
    def runs(self) -> list[dict[str, Any]]:
        """Metadata of every recorded run, oldest first (all pages if the server paginates)."""
        out: list[dict[str, Any]] = []
        while True:
            body = self._json("GET", "/api/runs", params={"offset": len(out)} if out else None)
            if isinstance(body, list):
                return body
            page = body.get("runs", [])
            out += page
            if not page or len(out) >= int(body.get("total", len(out))):
                return out

    def record(self, run_id: str) -> dict[str, Any]:
        """A run's metadata, summary (None while running), start parameters and parameter log."""
        result: dict[str, Any] = self._json("GET", f"/api/runs/{run_id}")
        return result

    def _csv_lines(self, run_id: str) -> Iterator[str]:
        try:
            with self._http.stream("GET", f"/api/runs/{run_id}/data.csv") as response:
                if response.status_code >= 400:
                    response.read()
                    message, detail = _message(response)
                    raise LabError(response.status_code, message, detail=detail)
                yield from response.iter_lines()
        except httpx.TransportError as exc:
            raise LabError(None, f"GET {self.url}/api/runs/{run_id}/data.csv: {exc}") from None

    def data(self, run_id: str) -> dict[str, np.ndarray]:
        """The sampled signals as float64 arrays by column name (``t`` [s], ``theta_m`` [rad], ...).

        Read from ``data.csv`` line by line; values are exact (the CSV has ``repr`` floats).
        """
        reader = csv.reader(line for line in self._csv_lines(run_id) if line)
        header = next(reader)
        blocks, rows = [], []
        for row in reader:
            rows.append([float(v) for v in row])
            if len(rows) == 65536:
                blocks.append(np.array(rows, dtype=float))
                rows = []
        blocks.append(np.array(rows, dtype=float).reshape(-1, len(header)))
        data = np.concatenate(blocks)
        return {name: data[:, i].copy() for i, name in enumerate(header)}

    def dataframe(self, run_id: str) -> pandas.DataFrame:
        """:meth:`data` as a pandas DataFrame indexed by ``t`` (needs pandas installed)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Lab.dataframe needs pandas: pip install pandas (or use Lab.data)") from None
        return pd.DataFrame(self.data(run_id)).set_index("t")

    def download(self, run_id: str, path: str | Path, *, fmt: str | None = None) -> Path:
        """Save the run as MCAP, MATLAB .mat or CSV at ``path`` (format from ``fmt`` or the suffix).

        Streamed to a temporary file next to ``path`` and renamed into place when complete.
        """
        path = Path(path)
        suffix = f".{fmt.lstrip('.')}" if fmt else path.suffix
        if suffix not in DOWNLOADS:
            raise ValueError(f"format {suffix!r}: expected one of {', '.join(DOWNLOADS)}")
        tmp = path.with_name(f".{path.name}.part")
        url = f"/api/runs/{run_id}/{DOWNLOADS[suffix]}"
        try:
            with self._http.stream("GET", url) as response:
                if response.status_code >= 400:
                    response.read()
                    message, detail = _message(response)
                    raise LabError(response.status_code, message, detail=detail)
                with open(tmp, "wb") as fh:
                    for block in response.iter_bytes():
                        fh.write(block)
            os.replace(tmp, path)
        except httpx.TransportError as exc:
            raise LabError(None, f"GET {self.url}{url}: {exc}") from None
        finally:
            tmp.unlink(missing_ok=True)
        return path

    # ---- jobs: experiments and sweeps ----
    def submit_experiments(self, specs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
        """Queue headless runs ``[{scenario, params, seed, duration_s}, ...]`` as one job; returns the job."""
        body = [{**spec, "params": _nested(spec["params"])} if spec.get("params") else dict(spec) for spec in specs]
        result: dict[str, Any] = self._json("POST", "/api/experiments", json=body)
        return result

    def submit_sweep(self, **request: Any) -> dict[str, Any]:
        """Queue a Monte Carlo sweep (fields of ``POST /api/sweeps``: omega0, seeds, ...); returns the job."""
        result: dict[str, Any] = self._json("POST", "/api/sweeps", json=request)
        return result

    def job(self, job_id: str) -> dict[str, Any]:
        """``GET /api/jobs/{id}``: state (queued, running, done, failed, cancelled), progress, result."""
        result: dict[str, Any] = self._json("GET", f"/api/jobs/{job_id}")
        return result

    def cancel(self, job_id: str) -> dict[str, Any]:
        """``POST /api/jobs/{id}/cancel``: cancel the job (it stays listed); returns its body."""
        result: dict[str, Any] = self._json("POST", f"/api/jobs/{job_id}/cancel")
        return result

    def delete_job(self, job_id: str) -> dict[str, Any]:
        """``DELETE /api/jobs/{id}``: cancel the job if live and forget it; returns its last body."""
        result: dict[str, Any] = self._json("DELETE", f"/api/jobs/{job_id}")
        return result

    def wait_job(self, job: str | Mapping[str, Any], *, timeout_s: float | None = None, poll_s: float = 0.2,
                 progress: bool | None = None) -> dict[str, Any]:
        """Follow a job until it is done, failed or cancelled, with a tqdm bar of its progress
        (``progress``: None draws it only on a terminal).

        Ctrl-C (KeyboardInterrupt) cancels the job on the server, then re-raises. Returns the
        final job body; see :meth:`result` to get the result or an error.
        """
        body = self.job(job) if isinstance(job, str) else dict(job)
        job_id = str(body["id"])
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        try:
            with tqdm(total=None, unit="run", desc=f"{body.get('kind', 'job')} {job_id}",
                      disable=_bar_off(progress)) as bar:
                while True:
                    done = (body.get("progress") or {}).get("done")
                    total = (body.get("progress") or {}).get("total")
                    if total is not None:
                        bar.total = total
                    if done is not None:
                        bar.n = done
                    bar.refresh()
                    if body.get("state") in JOB_ENDED:
                        return body
                    if deadline is not None and time.monotonic() > deadline:
                        raise LabError(None, f"job {job_id} still {body.get('state')} after {timeout_s} s")
                    time.sleep(poll_s)
                    body = self.job(job_id)
        except KeyboardInterrupt:
            self.cancel(job_id)
            raise

    @staticmethod
    def result(job: Mapping[str, Any]) -> Any:
        """The result of a finished job; LabError (status None) if it failed or was cancelled."""
        if job.get("state") != "done":
            raise LabError(None, f"job {job.get('id')} {job.get('state')}: {job.get('error') or 'no result'}",
                           detail=job.get("error"))
        return job.get("result")

    def experiments(self, specs: Sequence[Mapping[str, Any]], **wait_kw: Any) -> Any:
        """Submit experiments, follow them, return the job's result (one summary per spec)."""
        return self.result(self.wait_job(self.submit_experiments(specs), **wait_kw))

    def sweep(self, *, progress: bool | None = None, timeout_s: float | None = None, **request: Any) -> Any:
        """Submit a sweep, follow it, return the job's result (``{"fields", "rows", "summary"}``)."""
        return self.result(self.wait_job(self.submit_sweep(**request), progress=progress, timeout_s=timeout_s))
