#!/usr/bin/env python3
"""Diagnose, retune and compare against stages with concealed physics, in real processes.

For each stage (000's model plus one concealed effect, or two, or none) this runs:

1. `piezolab emulate --model NOMINAL --extra-physics EFFECT` as the true stage, over UDP;
2. `piezolab run` of the controller designed on the nominal model, for each signal
   (000's 1, 10 and 20 Hz sines and its complex signal CS), recording every run;
3. `piezolab diagnose` of the nominal model against the closed-loop CS recording;
4. `piezolab retune` of the controller on the augmented model the diagnosis wrote, with
   the diagnosis's estimate of the sensor noise in its simulations;
5. `piezolab run` of the retuned controller (built on the augmented model) on the same
   emulated stage, for each signal;
6. the two sets of runs side by side: RMSE and MAXE per signal (000 eqs 30-31), in
   the papers' Table 2 form.

Usage: scripts/retune_proof.py [--paper 000|001] [--sim] [--piezolab BIN] [--only NAME ...] [--out FILE.md]
Prints the Markdown table; the run reports and recordings stay in a work directory.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
EXAMPLES = os.path.join(ROOT, "examples")

NOISE = "sensor_noise:rms=0.001,seed=1"

# name, concealed physics (inline --extra-physics form), in words
STAGES = [
    ("none", "", "no concealed effect (sensor noise only)"),
    ("delay", "input_delay:samples=3", "input delay, 3 samples (0.6 ms)"),
    ("creep", "creep:tau_s=2,gain=0.04", "creep, tau 2 s, 4 %"),
    ("gain", "gain_error:factor=1.05", "gain error, 5 %"),
    ("rate", "rate_dependent_hysteresis:rate_s=0.0005", "rate-dependent hysteresis"),
    ("asym", "asymmetric_hysteresis:centre_v=5,quadratic=0.03,cubic=0",
     "asymmetric hysteresis"),
    ("mode", "structural_mode:freq_hz=1000,zeta=0.03,zero_freq_hz=1300,zero_zeta=0.05",
     "structural mode at 1 kHz"),
    ("saturation", "input_saturation:min=0,max=4.5", "input saturation at 4.5 V"),
    ("delay+creep+gain", "input_delay:samples=3;creep:tau_s=2,gain=0.04;gain_error:factor=1.05",
     "delay, creep and gain error"),
    ("rate+mode", "rate_dependent_hysteresis:rate_s=0.0005;"
     "structural_mode:freq_hz=1000,zeta=0.03,zero_freq_hz=1300,zero_zeta=0.05",
     "rate-dependent hysteresis and a structural mode"),
]

HALF_PI = "-1.5707963267948966"


def sines(amp, freqs_durations):
    """Sines of `amp` about `amp`, from rest (phase -pi/2)."""
    return [(f"{f:g} Hz", f"sine:amp_um={amp},offset_um={amp},freq_hz={f:g},phase_rad={HALF_PI}", d)
            for f, d in freqs_durations]


# Per paper: the nominal stage, the controller designed on it, the sensor noise, the
# signals (label, reference, duration s) and the stages (name, concealed physics, words).
PAPERS = {
    # 000: FF+MPC+I, sensor volts; its 1, 10, 20 Hz sines of 2.5 V and CS.
    "000": {
        "stage": "ming2018-stage.json",
        "controller": "ff-mpc-i.json",
        "noise": NOISE,
        "signals": sines(2.5, [(1, 2.0), (10, 1.0), (20, 1.0)])
        + [("CS", "cs:f_max_hz=0.9,scale=1", 10.0)],
        "stages": STAGES,
    },
    # 001: PI+HC+IS+SP at 20 kHz, um; sines of 10 um and CS over 0-20 um.
    "001": {
        "stage": "yang2014-stage.json",
        "controller": "pi-hc-is-sp.json",
        "noise": "sensor_noise:rms=0.01,seed=1",
        "signals": sines(10, [(1, 2.0), (10, 1.0), (20, 1.0)])
        + [("CS", "cs:f_max_hz=0.9,scale=4", 10.0)],
        "stages": [
            ("none", "", "no concealed effect (sensor noise only)"),
            ("delay", "input_delay:samples=20", "input delay, 20 samples (1 ms)"),
            ("creep", "creep:tau_s=2,gain=0.02", "creep, tau 2 s"),
            ("gain", "gain_error:factor=1.05", "gain error, 5 %"),
        ],
    },
}


class Emulator:
    """A `piezolab emulate` process on a free loopback port."""

    def __init__(self, piezolab, model, physics):
        args = [piezolab, "emulate", "--listen", "127.0.0.1:0", "--model", model]
        if physics:
            args += ["--extra-physics", physics]
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
        for line in self.proc.stdout:
            if line.startswith("listening on "):
                self.addr = line.split()[-1]
                break
        else:
            raise RuntimeError("emulate exited before listening")

    def close(self):
        self.proc.kill()
        self.proc.wait()


# A shared machine can be late by milliseconds: the run and the device wait that
# long for each other rather than end the run (the timing is the benchmarks' business).
PATIENCE = ["--max-overruns", "1000000000", "--watchdog-ticks", "1000",
            "--device-watchdog-periods", "1000"]


def run(piezolab, nominal, model, physics, controller, reference, duration, out, sim=False):
    """One closed-loop run over UDP on a fresh emulated stage (000's model plus the
    concealed physics), or with `sim` on `piezolab run`'s simulator playing the same
    stage (`--stage-model`); its report. `model` is the controller's model only."""
    common = ["--model", model, "--controller", controller, "--reference", reference,
              "--duration-s", str(duration), "--out", out, "--json"]
    if sim:
        args = [piezolab, "run", "--backend", "sim", "--stage-model", nominal, *common,
                "--max-overruns", "1000000000"]
        if physics:
            args += ["--extra-physics", physics]
        p = subprocess.run(args, capture_output=True, text=True)
    else:
        emu = Emulator(piezolab, nominal, physics)
        try:
            p = subprocess.run(
                [piezolab, "run", "--backend", f"udp://{emu.addr}", *common, *PATIENCE],
                capture_output=True, text=True)
        finally:
            emu.close()
    if not p.stdout.strip():
        raise RuntimeError(f"run failed: {p.stderr}")
    return json.loads(p.stdout)


def check(args):
    p = subprocess.run(args, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{' '.join(args[:2])} failed: {p.stderr}")
    return p.stdout


def stage(piezolab, work, paper, name, concealed, controller, sim):
    physics = ";".join(x for x in (concealed, paper["noise"]) if x)
    nominal = os.path.join(EXAMPLES, paper["stage"])
    signals = paper["signals"]
    d = os.path.join(work, name)
    os.makedirs(d, exist_ok=True)
    before = {}
    for label, ref, dur in signals:
        rec = os.path.join(d, f"nominal-{label.replace(' ', '')}.csv")
        before[label] = run(piezolab, nominal, nominal, physics, controller, ref, dur, rec, sim)
    cs = os.path.join(d, "nominal-CS.csv")
    augmented = os.path.join(d, "augmented.json")
    unit = json.load(open(nominal))["output"]["unit"]
    said = check([piezolab, "diagnose", "--model", nominal, "--recording", cs,
                  "--output-unit", unit, "--report", os.path.join(d, "diagnosis.json"),
                  "--out-model", augmented])
    retuned = os.path.join(d, "retuned.json")
    refs = [a for r in signals[:3] for a in ("--reference", r[1])]
    check([piezolab, "retune", "--model", augmented, "--controller", controller,
           "--diagnosis", os.path.join(d, "diagnosis.json"), "--out", retuned, *refs])
    after = {}
    for label, ref, dur in signals:
        rec = os.path.join(d, f"retuned-{label.replace(' ', '')}.csv")
        after[label] = run(piezolab, nominal, augmented, physics, retuned, ref, dur, rec, sim)
    findings = [line.split(":")[0].split(". ", 1)[-1] for line in said.splitlines()
                if line[:1].isdigit()]
    return before, after, findings


def metric(report, key):
    t = report.get("tracking") or {}
    return t.get(key)


def table(rows, signals, unit):
    out = [f"| stage | found | signal | RMSE before ({unit}) | RMSE after ({unit}) | change | "
           f"MAXE before ({unit}) | MAXE after ({unit}) |",
           "|---|---|---|---|---|---|---|---|"]
    for (name, words), (before, after, findings) in rows:
        for i, (label, _, _) in enumerate(signals):
            rb, ra = metric(before[label], "rmse"), metric(after[label], "rmse")
            mb, ma = metric(before[label], "maxe"), metric(after[label], "maxe")
            change = f"{100.0 * (ra - rb) / rb:+.0f} %" if rb and ra is not None else "—"
            out.append("| {} | {} | {} | {:.4f} | {:.4f} | {} | {:.4f} | {:.4f} |".format(
                words if i == 0 else "", ", ".join(findings) or "nothing" if i == 0 else "",
                label, rb, ra, change, mb, ma))
    return "\n".join(out)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--piezolab", default=os.path.join(ROOT, "target/release/piezolab"))
    ap.add_argument("--paper", choices=sorted(PAPERS), default="000",
                    help="000: FF+MPC+I on 000's stage; 001: PI+HC+IS+SP on 001's")
    ap.add_argument("--only", nargs="*", help="stage names to run (default: all)")
    ap.add_argument("--out", help="also write the table to this Markdown file")
    ap.add_argument("--sim", action="store_true",
                    help="run on `piezolab run --backend sim --stage-model` (the same stage, "
                         "read at every tick however late the machine) instead of emulate over UDP")
    ap.add_argument("--work", help="directory for the recordings (default: a temporary one)")
    a = ap.parse_args()
    work = a.work or tempfile.mkdtemp(prefix="retune-proof-")
    rows = []
    paper = PAPERS[a.paper]
    controller = os.path.join(EXAMPLES, paper["controller"])
    for name, concealed, words in paper["stages"]:
        if a.only and name not in a.only:
            continue
        print(f"{name}: {words}", file=sys.stderr)
        rows.append(((name, words), stage(a.piezolab, work, paper, name, concealed, controller, a.sim)))
    unit = json.load(open(os.path.join(EXAMPLES, paper["stage"])))["output"]["unit"]
    text = table(rows, paper["signals"], unit)
    print(text)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    print(f"recordings in {work}", file=sys.stderr)


if __name__ == "__main__":
    main()
