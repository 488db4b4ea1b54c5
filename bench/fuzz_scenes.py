#!/usr/bin/env python3
"""Scene-mutation fuzzer (issue 34): mutates the bundled scenes and feeds them to `csph check`
and, when a mutant is accepted, to a short `csph run`, and counts the outcomes.

    python3 bench/fuzz_scenes.py [--bin target/release/csph] [--seconds 60] [--count N]
                                 [--seed 1] [--run-timeout 20]

Mutations of the TOML text, one or two per mutant: a value replaced by an extreme or a wrong
type (0, -1, 1e308, nan, inf, 1e-300, 2^70, "", a control character, [], {}, true, a long
string), a line deleted or duplicated, an unknown key inserted, the file truncated, invalid
UTF-8 inserted. Outcomes:

* check: `accepted`, `refused (names the file)`, `refused (no file named)`, and the defects
  `panic` (exit 101 or "panicked"), `crash` (killed by a signal), `hang` (no answer within
  10 s);
* run (accepted mutants only, `--set t_end=...` shortened so a run takes seconds): `ok`,
  `failed (non-zero exit, message)`, `panic`, `crash`, `timeout` (ran past --run-timeout:
  long, not necessarily wrong).

Exits 1 if any panic or crash was seen (CI runs it for a bounded time), printing each such
mutant's scene, mutation and the first lines of stderr (the seed reproduces the sequence).
Plain Python."""
import argparse, os, random, re, shutil, subprocess, sys, tempfile, time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VALUES = ["0", "-1", "1e308", "-1e308", "nan", "inf", "-inf", "1e-300", "1180591620717411303424",
          '""', '"\\u0007x"', "[]", "{}", "true", '"' + "x" * 5000 + '"', "[1e9, 1e9, 1e9]",
          "-0.0", "1e-9", "100000", '"zzz"']
LINE = re.compile(r'^(\s*[A-Za-z_][A-Za-z0-9_]*\s*=\s*)(.+)$')


def mutate(text, rng):
    """One mutation of the scene text: (new bytes, description)."""
    lines = text.split("\n")
    kinds = ["value", "value", "value", "delete", "duplicate", "unknown", "truncate", "utf8"]
    kind = rng.choice(kinds)
    if kind in ("value", "delete", "duplicate"):
        candidates = [i for i, l in enumerate(lines) if LINE.match(l) and not l.lstrip().startswith("#")]
        if not candidates:
            kind = "unknown"
        else:
            i = rng.choice(candidates)
            if kind == "value":
                m = LINE.match(lines[i])
                v = rng.choice(VALUES)
                lines[i] = m.group(1) + v
                return "\n".join(lines).encode(), f"line {i + 1}: {m.group(1).strip()} {v[:40]}"
            if kind == "delete":
                desc = f"line {i + 1} deleted: {lines[i].strip()[:60]}"
                del lines[i]
                return "\n".join(lines).encode(), desc
            lines.insert(i, lines[i])
            return "\n".join(lines).encode(), f"line {i + 1} duplicated: {lines[i].strip()[:60]}"
    if kind == "unknown":
        i = rng.randrange(len(lines) + 1)
        lines.insert(i, f"fuzz_key_{rng.randrange(100)} = 1")
        return "\n".join(lines).encode(), f"unknown key at line {i + 1}"
    data = text.encode()
    if kind == "truncate":
        k = rng.randrange(len(data))
        return data[:k], f"truncated at byte {k}"
    k = rng.randrange(len(data))
    return data[:k] + b"\xff\xfe" + data[k:], f"invalid UTF-8 at byte {k}"


def classify(proc, path, timed_out):
    if timed_out:
        return "hang"
    err = proc.stderr.decode(errors="replace")
    if proc.returncode < 0:
        return "crash"
    if proc.returncode == 101 or "panicked" in err:
        return "panic"
    if proc.returncode == 0:
        return "accepted"
    return "refused (names the file)" if os.path.basename(path) in err else "refused (no file named)"


def call(cmd, timeout):
    try:
        return subprocess.run(cmd, capture_output=True, timeout=timeout), False
    except subprocess.TimeoutExpired:
        return None, True


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", default=os.path.join(ROOT, "target", "release", "csph"))
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--count", type=int, default=0, help="stop after N mutants (0: by time)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--run-timeout", type=float, default=20.0)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    inputs = os.path.join(ROOT, "inputs")
    scenes = sorted(f for f in os.listdir(inputs) if f.endswith(".toml"))
    texts = {s: open(os.path.join(inputs, s), encoding="utf-8").read() for s in scenes}
    check_counts, run_counts, defects = {}, {}, []
    start, n = time.time(), 0
    work = tempfile.mkdtemp(prefix="csph_fuzz_")
    try:
        while (a.count and n < a.count) or (not a.count and time.time() - start < a.seconds):
            scene = rng.choice(scenes)
            data, desc = mutate(texts[scene], rng)
            if rng.random() < 0.3:
                try:
                    data, d2 = mutate(data.decode(), rng)
                    desc += "; " + d2
                except UnicodeDecodeError:
                    pass
            path = os.path.join(work, f"m{n}_{scene}")
            with open(path, "wb") as fh:
                fh.write(data)
            n += 1
            proc, to = call([a.bin, "check", path], 10)
            outcome = classify(proc, path, to)
            check_counts[outcome] = check_counts.get(outcome, 0) + 1
            if outcome in ("panic", "crash", "hang"):
                defects.append((scene, desc, "check", outcome, "" if proc is None else proc.stderr.decode(errors="replace")))
                continue
            if outcome != "accepted":
                continue
            out = os.path.join(work, f"out{n}")
            # a short run: the first 2 % of the scene's time (a scene error, if the mutant
            # broke t_end itself, counts as a failed run)
            m = re.search(r"^t_end\s*=\s*([0-9.eE+-]+)", texts[scene], re.M)
            t_end = float(m.group(1)) * 0.02 if m else 1e-9
            proc, to = call([a.bin, "run", path, "--out", out, "--quiet", "--set", f"t_end={t_end:g}"],
                            a.run_timeout)
            if to:
                r = "timeout"
            else:
                r = classify(proc, path, False)
                r = {"accepted": "ok"}.get(r, r)
                if r.startswith("refused"):
                    r = "failed (non-zero exit, message)"
            run_counts[r] = run_counts.get(r, 0) + 1
            if r in ("panic", "crash"):
                defects.append((scene, desc, "run", r, proc.stderr.decode(errors="replace")))
            shutil.rmtree(out, ignore_errors=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(f"{n} mutants in {time.time() - start:.0f} s (seed {a.seed})")
    print("| csph check | mutants |\n|---|---:|")
    for k in sorted(check_counts):
        print(f"| {k} | {check_counts[k]} |")
    print("\n| csph run (accepted mutants) | runs |\n|---|---:|")
    for k in sorted(run_counts):
        print(f"| {k} | {run_counts[k]} |")
    for scene, desc, stage, outcome, err in defects:
        print(f"\nDEFECT {outcome} at {stage}: {scene}: {desc}\n" + "\n".join(err.splitlines()[:6]))
    hard = [d for d in defects if d[3] in ("panic", "crash")]
    sys.exit(1 if hard else 0)


if __name__ == "__main__":
    main()
