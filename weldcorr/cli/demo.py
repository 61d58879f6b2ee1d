"""``weldcorr demo``: the whole loop on one machine with no hardware.

Starts a fake controller and the service (synthetic camera) on loopback, runs a cycle through
the HTTP API (capture, align, send), prints the correction, the quality figures and the
controller's variables after the send, writes the preview picture and says where the page is.
"""

from __future__ import annotations

import argparse
import contextlib
import secrets
import signal
import tempfile
import time
from pathlib import Path
from typing import Any

from cad.parts import ALL_PARTS
from weldcorr.cli.serve import check_port, say
from weldcorr.errors import ControllerError, InputError, WeldcorrError
from weldcorr.reasons import messages


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo", help="run capture, align and send against a fake controller (no hardware)",
        description="Start a fake controller and the service with the synthetic camera on "
        "127.0.0.1, run one full cycle through the HTTP API and print what the robot got.")
    p.add_argument("--part", default=None,
                   help=f"sample part ({', '.join(ALL_PARTS)}; default bracket)")
    p.add_argument("--port", type=int, default=0, help="service port (default: any free)")
    p.add_argument("--controller-port", type=int, default=0, help="fake controller port")
    p.add_argument("--data-dir", type=Path, help="where the service keeps its record "
                   "(default: a temporary folder)")
    p.add_argument("--preview", type=Path, default=Path("weldcorr-demo-preview.png"),
                   help="where to write the preview picture")
    p.add_argument("--seed", type=int, default=None, help="seed of the synthetic displacement")
    p.add_argument("--mode", choices=("reals", "frame"), default="reals",
                   help="correction variables: six REALs or one FRAME")
    p.add_argument("--keep-running", action="store_true",
                   help="leave the service and fake controller up until Ctrl-C")
    p.set_defaults(func=run)


def _check(res: Any, what: str) -> dict[str, Any]:
    if res.status_code >= 400:
        try:
            detail = res.json().get("detail")
        except ValueError:
            detail = res.text[:200]
        err = ControllerError if res.status_code == 502 else WeldcorrError
        raise err(f"{what} failed: HTTP {res.status_code}: {detail}")
    return res.json()


def _terminated(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt  # unwinds like Ctrl-C: servers stopped, temporary folder removed


def run(args: argparse.Namespace) -> int:
    """The demo; SIGTERM (``kill``, a service manager) stops it as Ctrl-C does, cleaning up."""
    previous = signal.signal(signal.SIGTERM, _terminated)
    try:
        return _run(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _demo_parts(part: str) -> dict[str, dict[str, str]]:
    """The cell's parts: the default sample parts and ``part`` (any shipped sample part)."""
    from cad.parts import ALL_PARTS, SAMPLE_PARTS
    from weldcorr.config.cell import SAMPLE_PREFIX

    if part not in ALL_PARTS:
        raise InputError(f"--part {part!r}: unknown sample part (known: {', '.join(ALL_PARTS)})")
    return {n: {"model": SAMPLE_PREFIX + n} for n in dict.fromkeys([*SAMPLE_PARTS, part])}


def _run(args: argparse.Namespace) -> int:
    import httpx

    from fake_controller.server import running_in_thread
    from weldcorr.config.cell import load_cell_config
    from weldcorr.service.app import create_app
    from weldcorr.service.runtime import CellRuntime
    from weldcorr.service.server import serve_in_thread

    check_port("--port", args.port)
    check_port("--controller-port", args.controller_port)
    parts = _demo_parts(args.part) if args.part else {}
    if not args.preview.resolve().parent.is_dir():  # known before the cycle, not after it
        raise InputError(f"--preview {args.preview}: folder {args.preview.resolve().parent} "
                         "does not exist")
    if args.preview.is_dir():
        raise InputError(f"--preview {args.preview} is a folder; give the picture's file name")
    token = secrets.token_urlsafe(24)
    with contextlib.ExitStack() as stack:
        data_dir = args.data_dir or Path(stack.enter_context(
            tempfile.TemporaryDirectory(prefix="weldcorr-demo-")))
        fake = stack.enter_context(running_in_thread(host="127.0.0.1", port=args.controller_port))
        cam: dict[str, Any] = {"source": "synthetic", "seed": args.seed}
        if args.part:
            cam["part"] = args.part
        cfg = load_cell_config(
            None, name="demo", camera=cam, data_dir=str(data_dir),
            controller={"host": "127.0.0.1", "port": fake.port,
                        "variables": {"mode": args.mode}},
            api={"tokens": [{"name": "demo-operator", "token": token, "role": "operator"}]},
            **({"default_part": args.part, "parts": parts} if args.part else {}))
        # Built before uvicorn, as `weldcorr serve` does: a data folder in use is one line, exit 2.
        runtime = CellRuntime(cfg)
        app = create_app(cfg, runtime=runtime)
        try:
            url = stack.enter_context(serve_in_thread(app, "127.0.0.1", args.port))
        except RuntimeError as exc:
            runtime.close()
            raise InputError(f"the service did not start: {exc}") from None
        except BaseException:
            runtime.close()
            raise
        say(f"fake controller on 127.0.0.1:{fake.port}; service on {url} (data in {data_dir})")
        headers = {"Authorization": f"Bearer {token}"}
        with httpx.Client(base_url=url, headers=headers, timeout=120.0) as http:
            t0 = time.perf_counter()
            out = _check(http.post("/cycle", json={"send": True}), "the cycle")
            elapsed = time.perf_counter() - t0
            _report(out, fake, cfg, elapsed, getattr(app.state.runtime.source, "last_C", None))
            png = http.get(out["alignment"]["preview_url"])
            if png.status_code == 200:
                args.preview.write_bytes(png.content)
                say(f"preview picture: {args.preview.resolve()}")
            else:
                say(f"preview picture: not available (HTTP {png.status_code})")
        if args.keep_running:
            say(f"operator page: {url}/   API docs: {url}/docs   token: {token}")
        else:
            say("run `weldcorr demo --keep-running` to keep the service up and open its "
                  "operator page (/) and API docs (/docs) in a browser")
        if not out["sent"]:
            say(out["note"])  # "not sent: ..." (after what a retry took)
            if not args.keep_running:
                return 3
        if args.keep_running:
            say("running; press Ctrl-C to stop")
            with contextlib.suppress(KeyboardInterrupt):
                while True:
                    time.sleep(1.0)
    return 0


def _truth(out: dict[str, Any], cfg: Any, C_true: Any) -> None:
    """The synthetic camera knows where it put the part: show how close the correction is.

    The error is measured on the part (its model's vertices moved by the true and by the found
    correction): C's translation column alone mixes in the rotation's lever arm about the base.
    """
    C_found = out["alignment"]["result"]["correction"]["matrix"]
    if C_true is None or C_found is None:
        return
    import numpy as np

    from cad.mesh import load_mesh
    from weldcorr.assembly import model_path
    from weldcorr.kuka import kuka_from_matrix

    C_true = np.asarray(C_true, dtype=np.float64)
    pc = cfg.parts[out["alignment"]["part"]]
    v = np.asarray(load_mesh(model_path(pc), units=pc.units).vertices, dtype=np.float64)
    moved = [v @ np.asarray(T, dtype=np.float64)[:3, :3].T + np.asarray(T)[:3, 3]
             for T in (C_true, C_found)]
    err = 1000.0 * np.linalg.norm(moved[0] - moved[1], axis=1)
    t = kuka_from_matrix(C_true)
    say(f"true displacement (synthetic camera): X {t.x_mm:+.3f} Y {t.y_mm:+.3f} Z {t.z_mm:+.3f} "
        f"mm, A {t.a_deg:+.4f} deg; error on the part: mean {err.mean():.3f} mm, max "
        f"{err.max():.3f} mm")


def _report(out: dict[str, Any], fake: Any, cfg: Any, elapsed_s: float, C_true: Any) -> None:
    a = out["alignment"]
    r = a["result"]
    k, q = r["correction"]["kuka"], r["quality"]
    verdict = "accepted" if a["accepted"] else "REJECTED: " + "; ".join(messages(r["reasons"]))
    for done in (out.get("retry") or {}).get("rounds", []):
        why = "; ".join(messages(done["reasons"]))
        say(f"alignment {done['alignment_id']} of capture {done['capture_id']} was refused only "
            f"as uncertain ({why}); {done['frames_added']} more frames of the same scene were "
            "taken")
    say(f"capture {out['capture']['id']} ({out['capture']['n_frames']} frames), alignment "
          f"{a['id']} of part {a['part']}: {verdict}")
    if k is not None:
        say("correction: " + "  ".join(f"{n.upper()} {k[n]:+.3f} mm" for n in "xyz") + "  "
            + "  ".join(f"{n.upper()} {k[n]:+.4f} deg" for n in "abc"))
    else:
        say("correction: none (no finite result)")
    _truth(out, cfg, C_true)
    t = r["timings_ms"]
    total_ms = t.get("total", sum(t.values()))

    def fig(value: float | None, fmt: str) -> str:
        return "n/a" if value is None else format(value, fmt)

    u = q.get("uncertainty") or {}
    held = (f", held to {fig(u.get('vertex_rms_mm'), '.3f')} mm / "
            f"{fig(u.get('rotation_deg'), '.3f')} deg (1 sigma)" if u else "")
    say(f"quality: fitness {fig(q['fitness'], '.3f')}, RMSE {fig(q['rmse_mm'], '.3f')} mm{held}, "
        f"pipeline {total_ms:.0f} ms, whole cycle over HTTP {elapsed_s * 1000:.0f} ms")
    if out["send"]:
        s = out["send"]
        say(f"sent as {cfg.controller.variables.seq} = {s['seq']}; the controller now holds:")
        for name in cfg.controller.variables.names():
            say(f"  {name:<12} {fake.store.text(name)}")
