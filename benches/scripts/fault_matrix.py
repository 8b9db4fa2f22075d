#!/usr/bin/env python3
"""The fault matrix: a signal sent to a coprocessor (or to the host) at a
moment of a render, for each device spec, and what came of it. Prints a
Markdown table: target, signal, spec, moment, exit status, seconds, and the
outcome (the image bit-identical to an undisturbed render, a clean failure
with no file, or what else happened).

    python3 benches/scripts/fault_matrix.py [path/to/phitrace]

Moments are fractions of the undisturbed render's time, measured first.
"""
import os
import signal
import subprocess
import sys
import tempfile
import time

BIN = sys.argv[1] if len(sys.argv) > 1 else "target/release/phitrace"
SCENE = ["render", "builtin:cornell", "--res", "192x192", "--samples", "96", "--tile", "32", "--watchdog", "1"]


def children(pid):
    out = []
    for p in os.listdir("/proc"):
        if p.isdigit():
            try:
                stat = open(f"/proc/{p}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(p))
    return out


def render(spec, out):
    return subprocess.Popen([BIN] + SCENE + ["--device", spec, "-q", "-o", out], stderr=subprocess.PIPE)


def main():
    with tempfile.TemporaryDirectory() as d:
        reference = os.path.join(d, "reference.exr")
        started = time.monotonic()
        assert render("omp:2", reference).wait() == 0
        base = time.monotonic() - started
        ref = open(reference, "rb").read()
        print(f"Undisturbed render: {base:.2f} s (omp:2). Watchdog 1 s.\n")
        print("| target | signal | spec | moment | exit | seconds | outcome |")
        print("|---|---|---|---|---|---|---|")
        specs = ["omp:1+mic", "mic", "mic:2"]
        rows = [("coprocessor", s, spec, m) for s in ["KILL", "STOP"] for spec in specs for m in [0.0, 0.3, 0.8]]
        rows += [("host", s, spec, m) for s in ["INT", "TERM", "KILL"] for spec in ["omp:1+mic", "mic"] for m in [0.3]]
        for target, sig, spec, moment in rows:
            out = os.path.join(d, "out.exr")
            if os.path.exists(out):
                os.remove(out)
            started = time.monotonic()
            p = render(spec, out)
            cops = []
            while not cops and p.poll() is None:
                cops = children(p.pid)
                time.sleep(0.001)
            time.sleep(moment * base)
            victim = cops[0] if target == "coprocessor" and cops else p.pid
            try:
                os.kill(victim, getattr(signal, "SIG" + sig))
            except ProcessLookupError:
                pass
            try:
                _, err = p.communicate(timeout=120)
            except subprocess.TimeoutExpired:
                p.kill()
                _, err = p.communicate()
            seconds = time.monotonic() - started
            err = err.decode(errors="replace")
            left = [f for f in os.listdir(d) if f != "reference.exr"]
            if p.returncode == 0 and os.path.exists(out):
                same = open(out, "rb").read() == ref
                outcome = "image bit-identical" if same else "IMAGE DIFFERS"
                if "warning" in err:
                    outcome += "; warning: " + err.split("warning:")[1].strip().split(";")[0][:70]
            elif p.returncode != 0 and not left:
                outcome = "failed cleanly, no file: " + (err.strip().splitlines() or [""])[-1][:80]
            else:
                outcome = f"LEFT {left}: {err.strip()[:80]}"
            # A coprocessor ends with its host (its parent-death signal); give the kernel a moment.
            deadline = time.monotonic() + 2
            while any(os.path.exists(f"/proc/{c}") for c in cops) and time.monotonic() < deadline:
                time.sleep(0.01)
            alive = [c for c in cops if os.path.exists(f"/proc/{c}")]
            if alive:
                outcome += f"; COPROCESSOR LEFT {alive}"
            print(f"| {target} | SIG{sig} | `{spec}` | {moment:.0%} | {p.returncode} | {seconds:.2f} | {outcome} |", flush=True)


if __name__ == "__main__":
    main()
