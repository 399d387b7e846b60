"""Virtual-phone benchmark: state transitions, observed steps, snapshots — each against a
baseline measured in the same run.  Writes the ``## Virtual phone`` section of
docs/BENCHMARKS.md and a montage of screens to docs/phone.png.

    python bench/bench_phone.py            # full run (~1 min on 2 cores)
    python bench/bench_phone.py --quick    # fewer repetitions, same figures' shape
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import io
import os
import pickle
import platform
import re
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import PIL  # noqa: E402
from PIL import Image  # noqa: E402

from environments.phone import TASKS, VirtualPhone, instantiate, reference_solution  # noqa: E402
from environments.phone.render import Renderer  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "BENCHMARKS.md")


def workload(seeds):
    """(task, actions) for every template's reference solution: ~400 steps per seed."""
    return [(t, reference_solution(t)) for t in (instantiate(tid, s) for s in seeds for tid in TASKS)]


def transitions(work, per_step=None) -> float:
    """execute() calls per second (resets between tasks are not timed)."""
    phone = VirtualPhone()
    n, spent, clock = 0, 0.0, time.perf_counter
    for task, actions in work:
        phone.reset_state(task)
        for a in actions:
            t0 = clock()
            phone.execute(a)
            if per_step is not None:
                per_step(phone)
            spent += clock() - t0
            n += 1
    return n / spent


def observed(work, phone_factory, observe=None) -> float:
    phone = phone_factory()
    n, t0 = 0, time.perf_counter()
    for task, actions in work:
        phone.reset_state(task)
        for a in actions:
            phone.execute(a)
            shot = observe(phone) if observe else phone.observe().screenshot
            hashlib.sha256(shot).hexdigest()
            n += 1
    return n / (time.perf_counter() - t0)


def naive_png(phone) -> bytes:
    """The baseline: paint from scratch (no text or tile caches) and save PNG with Pillow's defaults."""
    im = Renderer(phone.width, phone.height, cache_size=0).paint(phone.layout().ops)
    buf = io.BytesIO()
    im.save(buf, "PNG")
    return buf.getvalue()


def encode_ms(work, n) -> dict[str, float]:
    """Milliseconds to encode one painted 1080x2400 frame (the median screen of a task)."""
    phone = VirtualPhone()
    task, actions = next((t, a) for t, a in work if t.template == "shop.buy_with_coupon")
    phone.reset_state(task)
    for a in actions[:6]:
        phone.execute(a)
    im = phone.renderer.paint(phone.layout().ops)
    out = {}
    for name, kw in (("jpeg", {"format": "JPEG", "quality": 88}), ("png1", {"format": "PNG", "compress_level": 1}),
                     ("png", {"format": "PNG"})):
        t0 = time.perf_counter()
        for _ in range(n):
            im.save(io.BytesIO(), **kw)
        out[name] = (time.perf_counter() - t0) / n * 1000
    return out


def micro(fn, n) -> float:
    t0 = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t0) / n * 1e6


def montage(path: str) -> None:
    shots = []
    phone = VirtualPhone()

    def grab(task_id, seed, upto, caption):
        task = instantiate(task_id, seed)
        phone.reset_state(task)
        for a in reference_solution(task)[:upto]:
            phone.execute(a)
        shots.append((phone.renderer.paint(phone.layout().ops), caption))

    grab("launcher.open_app", 0, 0, "home")
    grab("contacts.favourite", 1, 1, "list")
    grab("contacts.delete_contact", 0, -1, "dialog")
    grab("maps.route", 0, -3, "maps place: Route / Book a ride")
    grab("messages.send_message", 0, 4, "typing")
    w, h = 432, 960
    sheet = Image.new("RGB", (len(shots) * (w + 24) + 24, h + 48), (235, 236, 240))
    for i, (im, _) in enumerate(shots):
        sheet.paste(im.resize((w, h), Image.LANCZOS), (24 + i * (w + 24), 24))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    sheet.save(path, optimize=True)


def write_section(text: str) -> None:
    old = open(DOC).read() if os.path.exists(DOC) else "# Benchmarks\n"
    section = "## Virtual phone\n"
    pattern = re.compile(r"^## Virtual phone\n.*?(?=^## |\Z)", re.S | re.M)
    new = pattern.sub(lambda m: text, old) if pattern.search(old) else old.rstrip("\n") + "\n\n" + text
    assert new.count(section) == 1
    tmp = DOC + ".tmp"
    with open(tmp, "w") as f:
        f.write(new)
    os.replace(tmp, DOC)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-write", action="store_true", help="print only; leave docs/ alone")
    args = ap.parse_args()
    seeds = (0,) if args.quick else (0, 1, 2)
    work = workload(seeds)
    steps = sum(len(a) for _, a in work)

    tr = transitions(work)
    tr_deep = transitions(work, lambda p: copy.deepcopy(p._state))
    tr_snap = transitions(work, lambda p: p.restore(p.snapshot()))

    # every observed-steps figure, m2's and the baseline's, runs the same workload
    obs_work = workload((0,)) if not args.quick else work[:30]
    obs_steps = sum(len(a) for _, a in obs_work)
    ob = observed(obs_work, VirtualPhone)
    ob_nocache = observed(obs_work, lambda: VirtualPhone(render_cache=0))
    ob_png = observed(obs_work, lambda: VirtualPhone(render_cache=0, image_format="png"))
    ob_naive = observed(obs_work, VirtualPhone, naive_png)
    ms_encode = encode_ms(work, 5 if args.quick else 20)

    phone = VirtualPhone()
    task, actions = next((t, a) for t, a in work if t.template == "shop.buy_with_coupon")
    phone.reset_state(task)
    for a in actions[:10]:
        phone.execute(a)
    snap = phone.snapshot()
    raw = pickle.dumps(phone._state)
    n = 3000
    us_snap = micro(phone.snapshot, n)
    us_restore = micro(lambda: phone.restore(snap), n)
    us_pickle = micro(lambda: pickle.dumps(phone._state), n)
    us_unpickle = micro(lambda: pickle.loads(raw), n)
    us_deep = micro(lambda: copy.deepcopy(phone._state), n // 10)
    sizes = {fmt: len(VirtualPhone(image_format=fmt).observe().screenshot) for fmt in ("jpeg", "png")}

    cmd = "python bench/bench_phone.py" + (" --quick" if args.quick else "")
    rows = [
        ("state transitions / s (no rendering)", f"{tr:,.0f}",
         f"{tr_deep:,.0f} with a copy.deepcopy of the state per step", ">= 2,000"),
        ("transitions / s with snapshot+restore per step", f"{tr_snap:,.0f}", "(the miner's pattern)", ""),
        ("observed steps / s, 1080x2400, JPEG q88 + sha256, screen cache", f"{ob:,.0f}",
         f"{ob_naive:,.1f} painting from scratch + Pillow default PNG", ">= 50"),
        ("observed steps / s, no screen cache (JPEG)", f"{ob_nocache:,.0f}", "", ""),
        ("observed steps / s, no screen cache, PNG compress_level=1", f"{ob_png:,.0f}", "", ""),
        ("snapshot (µs)", f"{us_snap:,.1f}",
         f"pickle.dumps of the state {us_pickle:,.1f}; deepcopy {us_deep:,.0f}", ""),
        ("restore (µs)", f"{us_restore:,.1f}", f"pickle.loads {us_unpickle:,.1f}", ""),
    ]
    lines = ["## Virtual phone", "",
             f"`{cmd}` — {platform.python_implementation()} {platform.python_version()}, Pillow {PIL.__version__}, "
             f"{os.cpu_count()} CPUs, one core used. Workload: the reference solutions of all {len(TASKS)} templates "
             f"for seeds {', '.join(map(str, seeds))} ({steps} steps; the observed-steps rows, baseline included, all "
             f"run the same {obs_steps} steps); each figure's baseline ran in the same process.",
             "", "| measure | m2 | baseline | target |", "| --- | ---: | --- | --- |"]
    lines += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    lines += ["", f"Load average at the end of the run: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores (other "
              "jobs share this machine: compare each figure with its baseline, not with other runs).",
              "",
              "Why these choices: `execute()` never renders; `observe()` lays out once and looks the frame up in an "
              "LRU cache keyed by its draw operations (identical screens share one image); text masks and the "
              "keyboard tile are cached, so a new frame is a few pastes. Screenshots are **JPEG, quality 88** "
              f"(`Observation.image_format == \"jpeg\"`, ~{sizes['jpeg'] // 1024} KB for the home screen vs "
              f"~{sizes['png'] // 1024} KB as PNG level 1): encoding a 1080x2400 frame measured "
              f"{ms_encode['jpeg']:.1f} ms "
              f"as JPEG, {ms_encode['png1']:.1f} ms as PNG level 1 and {ms_encode['png']:.1f} ms with Pillow's PNG "
              "defaults. `VirtualPhone(image_format=\"png\")` gives lossless "
              "frames when they matter more than speed. Snapshots are `pickle` (protocol 5) of a plain-data state "
              "with a 6-byte header; the phone also remembers the screen layout of its last 256 snapshots, so a "
              "restore that a search repeats needs no new layout (that bookkeeping is the gap between snapshot "
              "and pickle above); deepcopy is the slower alternative.",
              "", "![screens](phone.png)", ""]
    text = "\n".join(lines)
    print(text)
    if not args.no_write:
        write_section(text)
        montage(os.path.join(ROOT, "docs", "phone.png"))
        print(f"wrote {os.path.relpath(DOC, ROOT)} and docs/phone.png")


if __name__ == "__main__":
    main()
