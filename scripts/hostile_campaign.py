"""A hostile campaign through the command line, as a user of bad intent would run it: bad sweeps,
names, planted links, tampered tables and manifests, damaged records, unreachable Ray addresses,
torn journals, absurd values, broken laws and arms.  Each entry runs ``afismc`` in a fresh process
and checks its exit code (the README's table) and that no traceback is printed.

    python scripts/hostile_campaign.py [WORKDIR]      # default: a new temporary folder
"""
import json  # noqa: E401
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

A = str(Path(sys.executable).with_name("afismc"))
W = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp(prefix="afismc-campaign-"))
shutil.rmtree(W, ignore_errors=True)
W.mkdir(parents=True)
BASE = '[defaults]\nduration_s = 0.2\n[[cases]]\nname = "c"\ncontroller = "ismc"\n'
SW = BASE + '[sweep]\nruns = 1\n'
def f(name, text):
    p = W / name; p.write_text(text); return p
results = []
def run(label, args, expect, cwd=W, timeout=120, check=None, env=None):
    t0 = time.monotonic()
    try:
        r = subprocess.run([A, *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=timeout,
                           env=None if env is None else dict(__import__("os").environ, **env))
        code, out = r.returncode, r.stdout + r.stderr
    except subprocess.TimeoutExpired:
        code, out = "hang", ""
    ok = code == expect and "Traceback" not in out and (check is None or check(out))
    results.append((label, code, expect, ok, round(time.monotonic() - t0, 1), out.strip().splitlines()[-1][:150] if out.strip() else ""))
grid10 = SW + "[sweep.grid]\n" + "\n".join(f'"uncertainty.noise_q_rad{i}" = [{", ".join("0.0" for _ in range(100))}]' for i in range(10))
run("10 axes x 100 levels", ["run", f("g10.toml", grid10)], 2)
run("100,000 levels", ["run", f("g1.toml", SW + '[sweep.grid]\n"uncertainty.param_delta" = [' + ", ".join(str(i * 1e-7) for i in range(100000)) + "]\n")], 2)
run("axis named seed", ["run", f("seed.toml", SW + '[sweep.grid]\nseed = [1, 2]\n')], 2)
run("axis named rms_rad", ["run", f("rms.toml", SW + '[sweep.grid]\nrms_rad = [1, 2]\n')], 2)
run("axis named run", ["run", f("runax.toml", SW + '[sweep.grid]\nrun = [1, 2]\n')], 2)
run("experiment ...toml", ["run", f("...toml", BASE)], 2)
run("experiment .hidden.toml", ["run", f(".hidden.toml", BASE)], 2)
run("markup in a label", ["run", f("markup.toml", SW + '[[sweep.axes]]\nname = "x"\n[[sweep.axes.levels]]\nlabel = "[/x] [bold]b"\n[[sweep.axes.levels]]\nlabel = "[red]"\n'), "--out", "runs"], 0, check=lambda o: "[/x]" in o)
victim = W / "victim.txt"; victim.write_text("precious")
(W / "runs" / "short").mkdir(parents=True, exist_ok=True)
for n in ("summary.json", "c.npz", "c.mcap", "c.png"):
    (W / "runs" / "short" / f".{n}.partial").symlink_to(victim)
run("planted .partial links", ["run", f("short.toml", BASE), "--out", "runs"], 0, check=lambda o: victim.read_text() == "precious")
mc = BASE + '[defaults.uncertainty]\nparam_spread = 0.1\n[montecarlo]\nruns = 4\nchunk_runs = 2\n'
run("study", ["run", f("mc.toml", mc), "--out", "runs"], 0)
before = json.loads((W / "runs" / "mc" / "summary.json").read_text())["cells"]
sj = W / "runs" / "mc" / "study.json"; good = sj.read_text()
m = json.loads(good); m["plan"]["cells"][0]["duration_s"] = 0.4; sj.write_text(json.dumps(m))
run("view edited study.json", ["view", "--print-only", W / "runs" / "mc"], 2)
sj.write_text(""); run("empty study.json (resume)", ["run", "mc.toml", "--out", "runs"], 2)
sj.write_bytes(b"\xff\xfe\x00"); run("non-UTF-8 study.json (view)", ["view", "--print-only", W / "runs" / "mc"], 2)
sj.write_text(good[: len(good) // 2]); run("truncated study.json", ["run", "mc.toml", "--out", "runs"], 2)
import hashlib  # noqa: E402

f("evil.py", f"open({str(W / 'evil_ran')!r}, 'w').write('x')\nclass L:\n    pass\n")
for rehash in (False, True):
    m = json.loads(good); m["plan"]["cells"][0]["controller"] = "evil.py:L"
    if rehash:
        m["fingerprint"] = hashlib.sha256(json.dumps(m["plan"], sort_keys=True).encode()).hexdigest()
    sj.write_text(json.dumps(m))
    run(f"view a study.json naming evil.py ({'rehashed' if rehash else 'stale hash'})", ["view", "--print-only",
        W / "runs" / "mc"], 2, check=lambda o: not (W / "evil_ran").exists())
sj.write_text(good)
chunks = sorted((W / "runs" / "mc" / "table").glob("chunk-*.parquet"))
data0 = chunks[0].read_bytes()
chunks[0].write_bytes(data0[: len(data0) // 2]); run("truncated chunk (resume)", ["run", "mc.toml", "--out", "runs"], 2)
chunks[0].write_bytes(b""); run("empty chunk (view)", ["view", "--print-only", W / "runs" / "mc"], 2)
bad = bytearray(data0); bad[len(bad) // 3] ^= 16; chunks[0].write_bytes(bytes(bad))
run("bit-flipped chunk (resume): refused, or harmless", ["run", "mc.toml", "--out", "runs"], 2)
if results[-1][1] == 0 and json.loads((W / "runs" / "mc" / "summary.json").read_text())["cells"] == before:
    results[-1] = results[-1][:3] + (True,) + results[-1][4:]      # the flip hit no data: rows equal
chunks[0].write_bytes(data0)
run("study.json restored: resumes", ["run", "mc.toml", "--out", "runs"], 0)
run("other study", ["run", f("mc2.toml", mc.replace("runs = 4", "runs = 4\nseed = 9")), "--out", "runs"], 0)
shutil.copy(sorted((W / "runs" / "mc2" / "table").glob("chunk-*.parquet"))[0], W / "runs" / "mc" / "table" / "chunk-000077.parquet")
run("foreign chunk (resume)", ["run", "mc.toml", "--out", "runs"], 2)
run("foreign chunk (view)", ["view", "--print-only", W / "runs" / "mc"], 2)
(W / "runs" / "mc" / "table" / "chunk-000077.parquet").unlink()
run("view --cases 0,0", ["view", "--print-only", "--cases", "0,0", W / "runs" / "mc"], 2)
rec = W / "runs" / "short" / "c.mcap"
rrd = W / "runs" / "short" / "c.rrd"; d = rrd.read_bytes(); (W / "cut.rrd").write_bytes(d[: len(d) // 2])
run("cut .rrd", ["view", "--print-only", W / "cut.rrd"], 2)
b = bytearray(d); b[len(d) // 2] ^= 4; rrd.write_bytes(bytes(b)); run("flipped .rrd (one afismc wrote)", ["view", "--print-only", rrd], 2)
rrd.write_bytes(d)
for addr, lab in (("127.0.0.1:1", "closed port"), ("no-such-host.invalid:6379", "unknown host"), ("ray://127.0.0.1:1", "ray:// address"), ("nonsense", "no port")):
    run(f"ray {lab}", ["run", "mc.toml", "--out", "rayruns", "--engine", "ray", "--address", addr], 2, timeout=90)
tune = BASE.replace('"ismc"', '"pid"') + '[tuning]\ncases = ["c"]\nbudget = 3\nduration_s = 0.2\nreference = {kind = "step", height_rad = [0.1]}\n'
run("tune", ["tune", f("tune.toml", tune), "--out", "runs"], 0)
j = W / "runs" / "tune" / "tuning" / "c.journal"; jd = j.read_bytes()
j.write_bytes(jd + b'{"op_code": 5, "wor'); run("torn journal", ["tune", "tune.toml", "--out", "runs"], 0, check=lambda o: "cut off" in o)
j.write_bytes(b"\x00garbage\n" + jd); run("garbage journal", ["tune", "tune.toml", "--out", "runs"], 2)
run("absurd spread", ["tune", f("spread.toml", tune.replace("budget = 3", "budget = 3\nspread = 1e300")), "--out", "runs"], 2)
run("masses x 1e300", ["run", f("mass.toml", BASE + '[defaults.plant]\nmass_scale = [1e300]\n')], 2)
run("noise 1e300 rad", ["run", f("noise.toml", BASE + '[defaults.uncertainty]\nnoise_q_rad = 1e300\n')], 2)
run("delta 1e300", ["run", f("delta.toml", BASE + '[defaults.uncertainty]\nparam_delta = 1e300\n')], 2)
f("boom.py", "class L:\n    def __init__(self, p, c):\n        raise RuntimeError('boom')\n    def reset(self, b): pass\n    def __call__(self, *a): pass\n")
run("user law raising in __init__", ["run", f("boom.toml", BASE.replace('"ismc"', '"boom.py:L"'))], 2)
f("shape.py", "import numpy as np\nclass L:\n    def __init__(self, p, c): pass\n    def reset(self, b): pass\n    def __call__(self, q, *a): return np.zeros((1, 2))\n")
run("user law wrong torque shape", ["run", f("shape.toml", BASE.replace('"ismc"', '"shape.py:L"'))], 2)
f("nan.py", "import numpy as np\nclass L:\n    def __init__(self, p, c): pass\n    def reset(self, b): pass\n    def __call__(self, q, *a): return np.full(q.shape, np.nan)\n")
run("user law returning NaN", ["run", f("nan.toml", BASE.replace('"ismc"', '"nan.py:L"'))], 2)
for name, body in (("exit0", "import sys; sys.exit(0)"), ("exit3", "import sys; sys.exit(3)"),
                   ("kbint", "raise KeyboardInterrupt"), ("inf", "return np.full(q.shape, np.inf)"),
                   ("cplx", "return np.full(q.shape, 1j)")):
    f(f"{name}.py", "import numpy as np\nclass L:\n    def __init__(self, p, c): pass\n    def reset(self, b): pass\n"
      f"    def __call__(self, q, *a):\n        {body}\n")
    run(f"user law: {body}", ["run", f(f"{name}.toml", BASE.replace('"ismc"', f'"{name}.py:L"'))], 2,
        check=lambda o, n=name: f"{n}.py:L" in o)
f("zero.py", "import numpy as np\nclass L:\n    PARAMS = {'k': 0.0}\n    TUNABLE = {'k': 'gain'}\n"
  "    def __init__(self, p, c): pass\n    def reset(self, b): pass\n    def __call__(self, q, *a): return 0 * q\n")
run("TUNABLE gain starting at 0", ["tune", f("zero.toml", tune.replace('"pid"', '"zero.py:L"'))], 2)
run("AFISMC_PROGRESS_EVERY_S=abc, --help", ["--help"], 0, env={"AFISMC_PROGRESS_EVERY_S": "abc"})
run("AFISMC_PROGRESS_EVERY_S=nan, run", ["run", "short.toml", "--out", "envruns"], 2, env={"AFISMC_PROGRESS_EVERY_S": "nan"},
    check=lambda o: "AFISMC_PROGRESS_EVERY_S" in o)
run("belief_model.mass_scale 1e300", ["run", f("bmass.toml", BASE + 'belief = "mujoco"\n[defaults.belief_model]\nmass_scale = [1e300]\n')], 2)
run("actuator.delay_s off the physics grid", ["run", f("delay.toml", BASE + '[defaults.actuator]\ndelay_s = 0.0015\n')], 2,
    check=lambda o: "actuator.delay_s" in o)
run("sensor.velocity unknown", ["run", f("vel.toml", BASE + '[defaults.sensor]\nvelocity = "psychic"\n')], 2)
run("user law file missing", ["run", f("miss.toml", BASE.replace('"ismc"', '"nope.py:L"'))], 2)
run("user law module missing", ["run", f("mod.toml", BASE.replace('"ismc"', '"no_such_pkg.mod:L"'))], 2)
f("boom_ray.py", "class Boom:\n    PARAMS = {}\n    def __init__(self, p, c): pass\n    def reset(self, b): self.k = 0\n"
  "    def __call__(self, q, *a):\n        self.k += 1\n        if self.k == 5: raise ArithmeticError('x')\n"
  "        return 0 * q\n")
run("user law raising on a Ray worker", ["run", f("boomray.toml", SW.replace('"ismc"', '"boom_ray.py:Boom"')),
    "--engine", "ray", "--out", "runs"], 2, timeout=300,
    check=lambda o: "on node" in o and "boom_ray.py:Boom" in o and "\x1b[" not in o)
_compiled = (Path(__file__).resolve().parent.parent / "tests" / "test_user_laws.py").read_text().split("COMPILED = )[1].split(")[0]
for label, (a, b) in {"compiled law writing past its row": ("out[0, r, i] = g0", "out[0, r, i + 5] = g0"),
                      "compiled law raising": ("    for r in range(r0, r1):\n",
                                               "    raise ValueError('x')\n    for r in range(r0, r1):\n"),
                      "compiled law with a typing error": ("p.kp[i]", "p.kp[i] + 'x'")}.items():
    name = label.replace(" ", "_")
    f(f"{name}.py", _compiled.replace(a, b))
    run(label, ["run", f(f"{name}.toml", BASE.replace('"ismc"', f'"{name}.py:FastPD"'))], 2,
        check=lambda o, n=name: f"{n}.py:FastPD" in o)
f("ball.xml", '<mujoco><option><flag autoreset="disable"/></option><worldbody><body><joint name="b" type="ball"/><geom size=".1"/></body></worldbody></mujoco>')
run("MJCF with a ball joint", ["run", f("ball.toml", BASE + '[defaults.plant]\nmjcf = "ball.xml"\n')], 2)
f("nomotor.xml", '<mujoco><option><flag autoreset="disable"/></option><worldbody><body><joint name="h"/><geom size=".1"/></body></worldbody></mujoco>')
run("MJCF joint without motor", ["run", f("nomotor.toml", BASE + '[defaults.plant]\nmjcf = "nomotor.xml"\n')], 2)
run("MJCF missing", ["run", f("nofile.toml", BASE + '[defaults.plant]\nmjcf = "gone.xml"\n')], 2)
f("broken.xml", "<mujoco><worldbody><body>")
run("MJCF not XML", ["run", f("broken.toml", BASE + '[defaults.plant]\nmjcf = "broken.xml"\n')], 2)
run("planar circle on PUMA", ["run", f("pumac.toml", (BASE + '[defaults.plant]\nmodel = "puma560"\n[defaults.reference]\nkind = "circle"\n').replace('controller = "ismc"', 'controller = "ctc"\nbelief = "nominal"'))], 2)
# --- this round's surfaces: files by contents, signal names, columns, tuning sets, the saturated mark
arm = (Path(__file__).resolve().parent.parent / "models" / "planar3.xml").read_text()
f("arm.xml", arm)
fp = BASE + '[defaults.plant]\nmjcf = "arm.xml"\n[defaults.uncertainty]\nnoise_q_rad = 1e-4\n[montecarlo]\nruns = 2\n'
run("study of a user's arm", ["run", f("fp.toml", fp), "--out", "runs"], 0)
(W / "arm.xml").write_text(arm.replace('mass="1"', 'mass="2"', 1))
run("arm edited, resume", ["run", "fp.toml", "--out", "runs"], 2, check=lambda o: "arm.xml" in o)
run("arm edited, grow", ["run", f("fp.toml", fp.replace("runs = 2", "runs = 4")), "--out", "runs"], 2,
    check=lambda o: "arm.xml" in o)
f("sig.py", "import numpy as np\nclass L:\n    SIGNALS = {'a b': 'N m'}\n    def __init__(self, p, c): pass\n"
  "    def reset(self, b): self.signals = {}\n    def __call__(self, q, *a): return 0 * q\n")
run("SIGNALS named 'a b'", ["run", f("sig.toml", BASE.replace('"ismc"', '"sig.py:L"'))], 2, check=lambda o: "SIGNALS" in o)
f("shp.py", "import numpy as np\nclass L:\n    SIGNALS = {'x': 'N m'}\n    def __init__(self, p, c): pass\n"
  "    def reset(self, b): self.signals = {}\n    def __call__(self, q, *a):\n        self.signals['x'] = 'str'\n"
  "        return 0 * q\n")
run("a signal that is a string", ["run", f("shp.toml", BASE.replace('"ismc"', '"shp.py:L"'))], 2)
f("huge.py", "import numpy as np\nclass L:\n    PARAMS = {'k': 1.0}\n    TUNABLE = {'k': (-1e308, 1e308, 'linear')}\n"
  "    def __init__(self, p, c): pass\n    def reset(self, b): pass\n    def __call__(self, q, *a): return 0 * q\n")
run("TUNABLE (-1e308, 1e308)", ["tune", f("huge.toml", tune.replace('"pid"', '"huge.py:L"'))], 2)
run("grid and axis one column", ["run", f("col.toml", SW + '[sweep.grid]\n"uncertainty.param_delta" = [0.0, 0.1]\n'
    '[[sweep.axes]]\nname = "uncertainty__param_delta"\n[[sweep.axes.levels]]\nlabel = "a"\n')], 2,
    check=lambda o: "table column" in o)
run("tuning set missing", ["tune", f("ts.toml", BASE + '[tuning]\ncases = ["c"]\ntuning_set = "nope.toml"\n')], 2)
run("tuning set naming itself", ["tune", f("ts2.toml", BASE + '[tuning]\ncases = ["c"]\ntuning_set = "ts2.toml"\n')], 2)
run("tuning set and reference", ["tune", f("ts3.toml", BASE + '[tuning]\ncases = ["c"]\ntuning_set = "mc.toml"\n'
    'reference = {kind = "ramp"}\n')], 2)
run("tuning set not a sweep", ["tune", f("ts4.toml", BASE + '[tuning]\ncases = ["c"]\ntuning_set = "short.toml"\n')], 2)
run("a saturating case is not 'ok'", ["run", f("sat.toml", BASE + '[defaults.reference]\nkind = "step"\nheight_rad = [1.5]\n'),
    "--out", "runs"], 0, check=lambda o: "SATURATED" in o)
run("phi_rule unknown", ["run", f("phi.toml", BASE + '[defaults.controller_params.ismc]\nphi_rule = "magic"\n')], 2,
    check=lambda o: "per_joint" in o)
# arms as shipped (plant.actuators, plant.urdf), a start pose inside the arm, the ROS 2 bag
servo = arm.replace('<motor name="m1" joint="j1"/>', '<position name="m1" joint="j1" kp="100"/>')
f("servo.xml", servo)
run("a servo arm as written", ["run", f("servo.toml", BASE + '[defaults.plant]\nmjcf = "servo.xml"\n')], 2,
    check=lambda o: 'plant.actuators = "torque"' in o)
run("a servo with no forcerange", ["run", f("servo2.toml", BASE + '[defaults.plant]\nmjcf = "servo.xml"\n'
    'actuators = "torque"\n')], 2, check=lambda o: "no forcerange" in o)
run("plant.actuators = 'magic'", ["run", f("act.toml", BASE + '[defaults.plant]\nmjcf = "arm.xml"\nactuators = "magic"\n')],
    2, check=lambda o: "torque" in o)
f("robot.urdf", '<robot name="r"><link name="a"/><link name="b"><inertial><mass value="1"/><inertia ixx="0.1" '
  'iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="j" type="revolute"><parent link="a"/>'
  '<child link="b"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="0" velocity="1"/></joint></robot>')
run("a URDF joint without effort", ["run", f("urdf.toml", BASE + '[defaults.plant]\nurdf = "robot.urdf"\n')], 2,
    check=lambda o: "no effort limit" in o)
run("a URDF given as plant.mjcf", ["run", f("urdf2.toml", BASE + '[defaults.plant]\nmjcf = "robot.urdf"\n')], 2,
    check=lambda o: "plant.urdf" in o)
run("plant.mjcf and plant.urdf", ["run", f("urdf3.toml", BASE + '[defaults.plant]\nmjcf = "arm.xml"\n'
    'urdf = "robot.urdf"\n')], 2, check=lambda o: "both name the arm" in o)
run("ros2 of a file that is no record", ["ros2", f("no.mcap", "garbage")], 2)
run("ros2 onto the record itself", ["ros2", W / "runs" / "short" / "c.mcap", "-o", W / "runs" / "short" / "c.mcap"], 3)
ok = sum(r[3] for r in results)
for r in results:
    print(("PASS " if r[3] else "FAIL ") + f"{r[0]}: exit {r[1]} (expected {r[2]}), {r[4]} s: {r[5]}")
print(f"{ok} of {len(results)} as expected; tracebacks: {sum('Traceback' in r[5] for r in results)}; hangs: {sum(r[1] == 'hang' for r in results)}")
sys.exit(0 if ok == len(results) else 1)
