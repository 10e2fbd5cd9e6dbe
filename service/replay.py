"""Replay a capture through the live path's decoders and navigators, as fast as it goes.

Writes ``est_cabin.csv`` and ``est_stewart.csv`` (every estimate the navigators made: the
published ones, at ``output.pose_rate_hz``; with ``every_sample`` one per IMU sample, four
times slower to write, same published poses; columns ``CSV_HEADER``: the DESIGN ones
``t,x,y,z,yaw,pitch,roll`` first, then the published 1-sigma ``sx,sy,sz`` in m in F and
``syaw,spitch,sroll`` in degrees, and the ``mode``) and ``published.jsonl`` (the poses the
live run published: the navigators and the same ``PoseDecimator`` pick them on estimate
time, so a capture of a live run gives its published poses back).
"""

from __future__ import annotations

import csv
import gc
import io
import json
import math
import re
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from itertools import islice
from pathlib import Path
from typing import Any, TextIO

from api_schema.config import FeedNavConfig
from fusion.types import NavEstimate, NavStatus
from service.capture import CaptureReader, CaptureRecord
from service.decoders import DecoderBank
from service.messages import pose_bytes
from service.pipeline import BODIES, Pipeline, PoseDecimator, Sample
from service.settings import validate_config

Progress = Callable[[float, float], None]
DESIGN_COLUMNS = ("t", "x", "y", "z", "yaw", "pitch", "roll")
SIGMA_COLUMNS = ("sx", "sy", "sz", "syaw", "spitch", "sroll")
CSV_HEADER = (*DESIGN_COLUMNS, *SIGMA_COLUMNS, "mode")
# records read, decoded and fused at a time (the output does not depend on it)
DECODE_RECORDS = 2048
BLOCK_RECORDS = 512  # the fused block before the output stopped depending on it (a size)
GC_YOUNG = 10_000  # the cyclic collector's youngest-generation threshold during a replay


@dataclass
class ReplayResult:
    records: int = 0
    samples: int = 0
    estimates: dict[str, int] = field(default_factory=dict)
    published: dict[str, int] = field(default_factory=dict)
    skipped: dict[str, int] = field(default_factory=dict)
    decoder_drops: dict[str, dict[str, int]] = field(default_factory=dict)
    navigator_errors: dict[str, int] = field(default_factory=dict)
    span_s: float = 0.0
    wall_s: float = 0.0
    files: dict[str, str] = field(default_factory=dict)
    # each problem a navigator raised (numbers masked): capture time it was first and last
    # seen (s after the first record) and how many 1 s checks saw it
    problems: dict[str, dict[str, Any]] = field(default_factory=dict)
    final_status: dict[str, dict[str, Any]] = field(default_factory=dict)

    @property
    def speedup(self) -> float:
        return self.span_s / self.wall_s if self.wall_s > 0 else float("inf")

    def as_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["speedup"] = self.speedup
        return d


def csv_row(e: NavEstimate) -> list[float | str]:
    """t, position in F [m], yaw/pitch/roll [deg], their 1-sigma (m, deg) as floats (csv
    writes each as its repr), and the mode's name: a row of ``CSV_HEADER``."""
    return [
        float(e.t),
        *map(float, e.pos_F),
        *map(float, e.ypr_deg),
        *map(float, e.sigma_pos_m),
        *map(float, e.sigma_att_deg),
        str(e.mode),  # a StrEnum: its value
    ]


def csv_line(e: NavEstimate) -> str:
    """The line ``csv.writer`` (its default dialect) writes of ``csv_row(e)``: each float's
    repr, the mode bare unless it holds a delimiter, quote or line break."""
    mode = str(e.mode)
    if _QUOTED.search(mode) is not None:
        out = io.StringIO()
        csv.writer(out).writerow(csv_row(e))
        return out.getvalue()
    nums = ",".join(
        [repr(float(v)) for v in (e.t, *e.pos_F, *e.ypr_deg, *e.sigma_pos_m, *e.sigma_att_deg)]
    )
    return f"{nums},{mode}\r\n"


_QUOTED = re.compile(r'[,"\r\n]')


def decode_block(bank: DecoderBank, block: list[CaptureRecord]) -> list[Sample]:
    """``bank.feed`` of every record of ``block``, the samples in the records' order
    (:func:`decode_records`' lists joined)."""
    return [s for o in decode_records(bank, block) for s in o]


def decode_records(bank: DecoderBank, block: list[CaptureRecord]) -> list[list[Sample]]:
    """``bank.feed`` of every record of ``block``: one list of samples per record.

    Each stream's received records of the block go to its decoder's ``feed_block`` at once
    (the IMU's and the GNSS receivers': they read their records column-wise), the others
    record by record through ``bank.feed``. The decoders are independent of each other, so
    decoding one stream's records ahead of another's changes nothing; each record's samples
    are those it completed. A ``feed_block`` that raises (a bug: decoders count what they
    refuse) loses its block's samples, counted once as ``decoder_error``.
    """
    groups: dict[str, list[int]] = {}
    for i, rec in enumerate(block):
        g = groups.get(rec.stream)
        if g is None:
            groups[rec.stream] = [i]
        else:
            g.append(i)
    outs: list[list[Sample]] = [_NONE] * len(block)
    feed = bank.feed
    for stream, idx in groups.items():
        dec = bank.decoders.get(stream)
        feed_block = getattr(dec, "feed_block", None)
        if feed_block is None or dec is None:
            for i in idx:
                rec = block[i]
                outs[i] = feed(stream, rec.dir, rec.data, rec.t)
            continue
        rx = [i for i in idx if block[i].dir == "rx"]  # bank.feed gives nothing for the rest
        try:
            got = feed_block([block[i].data for i in rx], [block[i].t for i in rx])
        except Exception:
            dec.stats.drop("decoder_error")
            continue
        for i, o in zip(rx, got, strict=True):
            outs[i] = o
    return outs


_NONE: list[Sample] = []  # (never appended to)


@contextmanager
def replay_collector() -> Iterator[None]:
    """The cyclic collector as a replay wants it, given back as it was at the end.

    The objects alive before (modules, compiled kernels, the configuration) are frozen out
    of its scans: each full collection walked all of them, ~160k, for nothing to collect
    (0.3 s of GC in a 5 s replay of the 170 s paper cut, and the decoders' 0.35 s more in
    caches). The youngest generation is collected after ``GC_YOUNG`` net allocations, not
    700: a replay allocates and frees in step (3 collections instead of 577). A freeze its
    caller made stays.
    """
    was_frozen = gc.get_freeze_count() > 0
    thresholds = gc.get_threshold()
    gc.freeze()
    gc.set_threshold(max(thresholds[0], GC_YOUNG), *thresholds[1:])
    try:
        yield
    finally:
        gc.set_threshold(*thresholds)
        if not was_frozen:
            gc.unfreeze()


def replay_capture(
    capture: str | Path,
    out_dir: str | Path,
    cfg: FeedNavConfig | None = None,
    progress: Progress | None = None,
    every_sample: bool = False,
) -> ReplayResult:
    """Run ``capture`` through decoders and navigators; write the trajectories to ``out_dir``."""
    reader = CaptureReader.open(capture)
    if cfg is None:
        cfg = validate_config(reader.config, f"{capture} (header config)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    bank = DecoderBank(cfg)
    pipeline = Pipeline.from_config(cfg, every_sample)
    decimator = PoseDecimator(cfg.output.pose_rate_hz)
    res = ReplayResult()
    files: dict[str, TextIO] = {}
    rows: dict[str, list[str]] = {}  # each body's lines of the block, written at its end
    for body in ("cabin", "stewart"):
        p = out / f"est_{body}.csv"
        fh: TextIO = p.open("w", newline="", encoding="utf-8")
        files[body] = fh
        csv.writer(fh).writerow(CSV_HEADER)
        rows[body] = []
        res.files[body] = str(p)
    pub_path = out / "published.jsonl"
    res.files["published"] = str(pub_path)
    t_end = reader.last_time()
    total = 0.0
    t_first: float | None = None
    t_last = 0.0
    wall0 = time.perf_counter()
    last_progress = 0.0
    decode, fuse, take = decode_records, pipeline.feed_one, decimator.take
    estimates, published = res.estimates, res.published
    n_records = n_samples = 0
    t_check = -math.inf
    statuses = pipeline.statuses  # (updated in place by the pipeline)
    try:
        with replay_collector(), pub_path.open("wb") as pub:
            records = reader.records()
            # a block of records is decoded, then its samples fused, in file order as one
            # by one would: each stage's code and data stay in the CPU's caches (about 17 %
            # less CPU on the paper capture than alternating every record). The decoders
            # read DECODE_RECORDS records at a time (each stream's at once, column-wise:
            # longer columns cost less per record). The output does not depend on the
            # block: the navigators' status() (which may update their state) is asked only
            # by the pipeline, every ``Pipeline.status_every`` samples as live, and the 1 s
            # problem check reads those statuses after the record whose capture time
            # reaches the next second
            while block := list(islice(records, DECODE_RECORDS)):
                outs = decode(bank, block)
                n_records += len(block)
                if t_first is None:
                    t_first = block[0].t
                    total = max(0.0, (t_end or t_first) - t_first)
                for rec, samples in zip(block, outs, strict=True):
                    if samples:
                        n_samples += len(samples)
                        for s in samples:
                            e = fuse(s)
                            if e is None:
                                continue
                            body = e.body
                            estimates[body] = estimates.get(body, 0) + 1
                            lines = rows.get(body)
                            if lines is not None:
                                lines.append(csv_line(e))
                            seq = take(e)
                            if seq is not None:
                                published[body] = published.get(body, 0) + 1
                                pub.write(pose_bytes(e, seq) + b"\n")
                    if rec.t >= t_check:
                        t_check = rec.t + 1.0
                        _note_problems(statuses, res.problems, rec.t - t_first)
                for body, lines in rows.items():
                    if lines:
                        files[body].write("".join(lines))
                        lines.clear()
                t_last = block[-1].t
                if progress is not None:
                    done = t_last - t_first
                    if done - last_progress > total / 200:
                        last_progress = done
                        progress(min(max(done, 0.0), total), total)
    finally:
        res.records, res.samples = n_records, n_samples
        for body, fh in files.items():
            fh.write("".join(rows[body]))  # (a block cut short by an error)
            fh.close()
    if progress is not None:
        progress(total, total)
    res.wall_s = time.perf_counter() - wall0
    res.span_s = (t_last - t_first) if t_first is not None else 0.0
    res.skipped = dict(reader.skipped)
    pipeline.refresh_status()  # the end of the capture: after its last estimate
    res.navigator_errors = dict(pipeline.stats.errors)
    for body, st in statuses.items():
        res.final_status[body] = {
            "mode": str(st.mode),
            "resets": st.resets,
            "last_reset_reason": st.last_reset_reason,
            "problems": list(st.problems),
            "detail": dict(st.detail),
        }
    for name, dec in bank.decoders.items():
        if dec.stats.dropped:
            res.decoder_drops[name] = dict(dec.stats.dropped)
    (out / "replay.json").write_text(json.dumps(res.as_dict(), indent=2) + "\n")
    return res


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def _note_problems(
    statuses: dict[str, NavStatus], seen: dict[str, dict[str, Any]], t_rel: float
) -> None:
    """Record the navigators' problems as of the pipeline's last status refresh, numbers
    masked, with when they were seen (no status() call here: it may change a navigator's
    state, and the pipeline asks for it at the same samples as live)."""
    for body in BODIES:
        st = statuses.get(body)
        if st is None:
            continue
        for p in st.problems:
            key = f"{body}: " + _NUMBER.sub("#", p)
            e = seen.get(key)
            if e is None:
                seen[key] = {"first_s": t_rel, "last_s": t_rel, "checks": 1, "example": p}
            else:
                e["last_s"] = t_rel
                e["checks"] += 1


def read_published(path: str | Path) -> list[dict[str, Any]]:
    with Path(path).open("rb") as f:
        return [json.loads(line) for line in f if line.strip()]
