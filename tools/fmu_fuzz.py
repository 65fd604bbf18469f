"""FMU call-sequence fuzzer: random sequences of FMI 2 or FMI 3 calls against the sensor FMU's
binary built with AddressSanitizer and UndefinedBehaviorSanitizer, through ctypes.

Each sequence is a pure function of (seed, index): instances instantiated with odd
arguments; setup and initialisation in any order; ``doStep`` from the time the instance
reached or another, with step sizes of 0, negative, NaN, not a multiple of ``dt``, or huge;
get and set with value references in and out of range and values NaN, Inf, 1e308; FMU states
got, set, serialised, deserialised (whole, cut short, random bytes) and freed, including
freed states and other instances' states; terminate, reset and free in any order; every
function with a null instance. Each call must return a status the standard defines, a call
the state machine forbids (or with bad arguments) must not return OK, nothing may crash or
trip a sanitizer, and once every instance of a sequence is freed the FMU holds no memory (a
counting allocator is linked into the fuzz binary, ``tools/fuzz_alloc.c``).

Calls on an instance after ``freeInstance`` are not made: the standard leaves them
undefined and no FMU can tell a freed instance from a live one without a process-wide
registry.

Usage::

    python tools/fmu_fuzz.py --fmi-version 2 --seconds 1800 --out out/fuzz2
    python tools/fmu_fuzz.py --replay out/fuzz2/reproducer-17.json

It prints the calls made and the failures found, and saves a reproducer (seed, index,
the calls, the sanitizer's report) for each failure; ``--replay`` runs one again.
"""

from __future__ import annotations

import argparse
import ctypes as C
import json
import math
import os
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TRACE = os.environ.get("VCS_FUZZ_TRACE") == "1"
ROOT = HERE.parent

OK, WARNING, DISCARD, ERROR, FATAL = 0, 1, 2, 3, 4
# the modes the fuzzer tracks (FMI 2 / FMI 3 co-simulation state machines)
INSTANTIATED, INIT, STEP, TERMINATED, BROKEN = "instantiated", "init", "step", "terminated", \
    "broken"
ODD_REALS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, -0.0, 5e-324, 1.0, -1.0, 3.5]


# -- build -----------------------------------------------------------------------------------
def build(work: Path, fmi_version: str, n_joints: int) -> dict:
    """The sanitized binary and what the fuzzer needs of the model description."""
    sys.path.insert(0, str(ROOT))
    from fmpy import read_model_description

    from fmu_build.build import compile_binary, stage_sources

    stage = work / f"stage{fmi_version}"
    shutil.rmtree(stage, ignore_errors=True)
    stage.mkdir(parents=True)
    token, dt = stage_sources(stage, n_joints, fmi_version)
    flags = ("-g", "-O1", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
             "-fno-sanitize-recover=all",
             "-Wl,--wrap=malloc,--wrap=calloc,--wrap=realloc,--wrap=free",
             str(HERE / "fuzz_alloc.c"))
    lib = compile_binary(stage, fmi_version, extra_flags=flags)
    md = read_model_description(str(stage / "modelDescription.xml"))
    variables = [dict(name=v.name, vr=v.valueReference, type=v.type, causality=v.causality,
                      variability=v.variability) for v in md.modelVariables]
    info = dict(lib=str(lib), token=token, dt=dt, fmi_version=fmi_version,
                resources=str(stage / "resources"),
                n_joints=n_joints, variables=variables)
    (work / f"fmu{fmi_version}.json").write_text(json.dumps(info))
    return info


# -- sequences -------------------------------------------------------------------------------
def sequence(seed: int, index: int, info: dict, length: int = 60) -> list[list]:
    """The calls of sequence ``index``: ``[function, args...]`` with symbolic handles."""
    rng = random.Random(seed * 1_000_003 + index)
    dt = info["dt"]
    vrs = [x["vr"] for x in info["variables"]]
    top = max(vrs) + 1
    calls: list[list] = []
    n_inst = 0
    n_state = 0
    n_blob = 0

    def inst():
        return rng.choice(["null"] + [f"i{k}" for k in range(n_inst)]) if n_inst else "null"

    def state():
        return rng.choice(["null", "garbage"] + [f"s{k}" for k in range(n_state)])

    def some_vrs():
        kind = rng.random()
        if kind < 0.6:
            return rng.sample(vrs, rng.randint(1, min(6, len(vrs))))
        if kind < 0.8:
            return [rng.choice([top, top + 7, 2**31 - 1, 2**32 - 1]), *rng.sample(vrs, 1)]
        return []

    if rng.random() < 0.6:
        # half the sequences start the way a master does, so the random calls that follow
        # reach the stepping instance as well as its edges
        calls += [["instantiate", "i0", {"name": "fuzz", "token": info["token"], "kind": 1,
                                         "logging": False}],
                  ["setup", "i0", 0.0, 10.0], ["enter_init", "i0", 0.0],
                  ["set", "i0", rng.sample(vrs, min(4, len(vrs))), "float", [0.5, 1.0, 2.0]],
                  ["exit_init", "i0"], ["do_step", "i0", 0.0, 10 * dt],
                  ["get_state", "i0", "s0", "new"]]
        n_inst, n_state = 1, 1
    for _ in range(length):
        r = rng.random()
        if r < 0.10 or n_inst == 0:
            good = rng.random() < 0.8
            calls.append(["instantiate", f"i{n_inst}", {
                "name": rng.choice(["fuzz", "", None, "x" * 300]) if not good else "fuzz",
                "token": info["token"] if good or rng.random() < 0.5 else
                rng.choice(["{wrong}", "", None]),
                "kind": 1 if good else rng.choice([0, 1, 2, 99]),
                "logging": rng.random() < 0.3}])
            n_inst += 1
        elif r < 0.16:
            calls.append(["setup", inst(), rng.choice(ODD_REALS), rng.choice(ODD_REALS)])
        elif r < 0.24:
            calls.append(["enter_init", inst(), rng.choice([0.0, 0.0, 1.0, math.nan, -5.0])])
        elif r < 0.32:
            calls.append(["exit_init", inst()])
        elif r < 0.48:
            h = rng.choice([dt, dt, 5 * dt, 20 * dt, 0.0, -dt, math.nan, math.inf, 1.5 * dt,
                            1e9, 1e12, 1e308, 5e-324, dt * (1 + 1e-3)])
            # "now": the time the runner saw the instance reach (a master's next point)
            t = rng.choice(["now", "now", "now", 0.0, 1.0, math.nan])
            calls.append(["do_step", inst(), t, h])
        elif r < 0.58:
            calls.append(["get", inst(), some_vrs(), rng.choice(["float", "int", "bool"])])
        elif r < 0.68:
            values = [rng.choice(ODD_REALS + [0.3, 2.0]) for _ in range(6)]
            calls.append(["set", inst(), some_vrs(), rng.choice(["float", "int", "bool"]),
                          values])
        elif r < 0.73:
            target = state() if rng.random() < 0.3 else "new"
            calls.append(["get_state", inst(), f"s{n_state}", target])
            n_state += 1
        elif r < 0.77:
            calls.append(["set_state", inst(), state()])
        elif r < 0.80:
            calls.append(["free_state", inst(), state()])
        elif r < 0.84:
            calls.append(["serialize", inst(), state(), f"b{n_blob}", rng.choice([1.0, 0.5, 0])])
            n_blob += 1
        elif r < 0.87:
            blob = rng.choice([f"b{k}" for k in range(n_blob)] + ["random", "cut"]) \
                if n_blob else "random"
            calls.append(["deserialize", inst(), blob, f"s{n_state}"])
            n_state += 1
        elif r < 0.91:
            calls.append(["terminate", inst()])
        elif r < 0.94:
            calls.append(["reset", inst()])
        elif r < 0.97:
            calls.append(["other", inst(), rng.randint(0, 7)])
        else:
            calls.append(["free", inst()])
    calls.append(["free_all"])
    return calls


# -- the FMI functions through ctypes ----------------------------------------------------------
class Failure(Exception):
    """A call broke a rule: its message says which."""


class Runner:
    """Runs sequences against the sanitized binary (in the sanitized child process)."""

    def __init__(self, info: dict):
        self.info = info
        self.v = info["fmi_version"]
        self.lib = C.CDLL(info["lib"])
        self.lib.vcs_fuzz_live_blocks.restype = C.c_long
        self.vars = {x["vr"]: x for x in info["variables"]}
        self.stats: dict[str, int] = {}          # "function status" -> calls
        self._callbacks()

    def _callbacks(self):
        lib = self.lib
        if self.v == "2":
            from fmpy.fmi2 import (
                fmi2CallbackAllocateMemoryTYPE,
                fmi2CallbackFreeMemoryTYPE,
                fmi2CallbackFunctions,
                fmi2CallbackLoggerTYPE,
            )

            def log(env, name, status, category, message):
                if status not in range(5):
                    raise Failure(f"logger called with status {status}")

            self._log = fmi2CallbackLoggerTYPE(log)
            cb = fmi2CallbackFunctions()
            cb.logger = self._log
            alloc = C.cast(lib.vcs_fuzz_calloc, C.c_void_p).value
            free = C.cast(lib.vcs_fuzz_free, C.c_void_p).value
            cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(alloc)
            cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
            self.cb = cb
            lib.fmi2Instantiate.restype = C.c_void_p
            lib.fmi2Instantiate.argtypes = [C.c_char_p, C.c_int, C.c_char_p, C.c_char_p,
                                            C.c_void_p, C.c_int, C.c_int]
        else:
            from fmpy.fmi3 import fmi3LogMessageCallback

            def log(env, status, category, message):
                if status not in range(5):
                    raise Failure(f"logger called with status {status}")

            self._log = fmi3LogMessageCallback(log)
            lib.fmi3InstantiateCoSimulation.restype = C.c_void_p
            lib.fmi3InstantiateCoSimulation.argtypes = [
                C.c_char_p, C.c_char_p, C.c_char_p, C.c_bool, C.c_bool, C.c_bool, C.c_bool,
                C.c_void_p, C.c_size_t, C.c_void_p, fmi3LogMessageCallback, C.c_void_p]

    def fn(self, name: str):
        f = getattr(self.lib, f"fmi{self.v}{name}")
        f.restype = C.c_int
        return f

    # one sequence ----------------------------------------------------------------------------
    def run(self, calls: list[list]) -> int:
        self.inst: dict[str, int | None] = {}
        self.mode: dict[str, str] = {}
        self.states: dict[str, tuple[str, C.c_void_p]] = {}   # name -> (owner, pointer)
        self.freed_states: dict[str, C.c_void_p] = {}
        self.blobs: dict[str, bytes] = {}
        self.time: dict[str, float] = {}        # instance -> the time it reached
        self.state_time: dict[str, float] = {}  # state or blob -> the time it holds
        made = 0
        for call in calls:
            getattr(self, f"_{call[0]}")(*call[1:])
            made += 1
        return made

    def _handle(self, name: str):
        return None if name == "null" else self.inst.get(name)

    def _check(self, what: str, status: int, may_ok: bool) -> int:
        if TRACE:
            print(f"    {what} -> {status}", file=sys.stderr)
        key = f"{what.split('(')[0]} {status}"
        self.stats[key] = self.stats.get(key, 0) + 1
        if status not in range(5):
            raise Failure(f"{what}: returned {status}, not an FMI status")
        if status == OK and not may_ok:
            raise Failure(f"{what}: returned OK where the standard forbids the call")
        return status

    def _live(self, name: str) -> bool:
        return name != "null" and self.inst.get(name) is not None

    def _instantiate(self, name: str, a: dict):
        def enc(text):
            return None if text is None else text.encode()

        good = a["token"] == self.info["token"] and a["name"] not in (None, "") and \
            a["kind"] == 1
        if self.v == "2":
            resources = Path(self.info["resources"]).as_uri()      # FMI 2: a URI
            h = self.lib.fmi2Instantiate(enc(a["name"]), a["kind"], enc(a["token"]),
                                         enc(resources),
                                         C.cast(C.pointer(self.cb), C.c_void_p), 0,
                                         1 if a["logging"] else 0)
        else:
            if a["kind"] != 1:
                a = dict(a, token="{wrong}")        # FMI 3: another instantiate function
            h = self.lib.fmi3InstantiateCoSimulation(
                enc(a["name"]), enc(a["token"]), enc(self.info["resources"] + "/"), False,
                a["logging"], False, False,
                None, 0, None, self._log, None)
        if good and not h:
            raise Failure(f"instantiate {name}: a valid instantiation failed")
        if not good and h and a["token"] != self.info["token"]:
            raise Failure(f"instantiate {name}: accepted the token {a['token']!r}")
        self.inst[name] = h or None
        self.mode[name] = INSTANTIATED
        self.time[name] = 0.0

    def _setup(self, name, start, stop):
        if self.v == "3":                     # no setup in FMI 3: enter_init carries it
            return self._enter_init(name, start, stop)
        h = self._handle(name)
        ok = self._live(name) and self.mode[name] == INSTANTIATED and math.isfinite(start)
        st = self.fn("SetupExperiment")(C.c_void_p(h), 0, C.c_double(0.0), C.c_double(start),
                                        1, C.c_double(stop))
        self._check(f"setupExperiment({name})", st, ok or (self._live(name) and st == OK))
        if st == OK:
            self.time[name] = start

    def _enter_init(self, name, start, stop=None):
        h = self._handle(name)
        ok = self._live(name) and self.mode[name] == INSTANTIATED
        if self.v == "2":
            st = self.fn("EnterInitializationMode")(C.c_void_p(h))
        else:
            st = self.fn("EnterInitializationMode")(C.c_void_p(h), False, C.c_double(0.0),
                                                    C.c_double(start), stop is not None,
                                                    C.c_double(stop or 0.0))
            ok = ok and math.isfinite(start)
            if st == OK:
                self.time[name] = start
        self._check(f"enterInitializationMode({name})", st, ok)
        if st == OK:
            self.mode[name] = INIT

    def _exit_init(self, name):
        h = self._handle(name)
        st = self.fn("ExitInitializationMode")(C.c_void_p(h))
        self._check(f"exitInitializationMode({name})", st,
                    self._live(name) and self.mode[name] == INIT)
        if st == OK:
            self.mode[name] = STEP

    def _do_step(self, name, t, h_step):
        h = self._handle(name)
        dt = self.info["dt"]
        if t == "now":
            t = self.time.get(name, 0.0)
        n = h_step / dt if math.isfinite(h_step) else math.nan
        # any step > 0 (it runs the samples it covers), at most 1e8 samples; a step from
        # another point than the one reached, or past the stop time, is refused: OK only
        # where these hold (the runner's time is a guess after some calls)
        fits = (math.isfinite(h_step) and h_step > 0 and math.isfinite(t) and math.isfinite(n)
                and n <= 1e8 + 1)
        ok = self._live(name) and self.mode[name] == STEP and fits
        if self.v == "2":
            st = self.fn("DoStep")(C.c_void_p(h), C.c_double(t), C.c_double(h_step), 1)
        else:
            flags = [C.c_bool() for _ in range(3)]
            last = C.c_double()
            st = self.fn("DoStep")(C.c_void_p(h), C.c_double(t), C.c_double(h_step), True,
                                   *(C.byref(f) for f in flags), C.byref(last))
        self._check(f"doStep({name}, t={t}, h={h_step})", st, ok)
        if st in (OK, 1):
            self.time[name] = t + h_step

    def _types(self, kind: str):
        if kind == "float":
            return ("Real" if self.v == "2" else "Float64"), C.c_double
        if kind == "int":
            return ("Integer" if self.v == "2" else "Int32"), C.c_int32
        return "Boolean", (C.c_int if self.v == "2" else C.c_bool)

    def _vr_ok(self, vrs, kind: str, setting: bool) -> bool:
        want = {"float": ("Real", "Float64"), "int": ("Integer", "Int32", "Enumeration"),
                "bool": ("Boolean",)}[kind]
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None or var["type"] not in want:
                return False
            if setting and var["causality"] not in ("input", "parameter"):
                return False
        return bool(vrs) or True

    def _get(self, name, vrs, kind):
        h = self._handle(name)
        fname, ctype = self._types(kind)
        n = len(vrs)
        arr = (C.c_uint32 * max(n, 1))(*vrs)
        out = (ctype * max(8 * n, 1))()
        if self.v == "2":
            st = self.fn(f"Get{fname}")(C.c_void_p(h), arr, C.c_size_t(n), out)
        else:
            st = self.fn(f"Get{fname}")(C.c_void_p(h), arr, C.c_size_t(n), out,
                                        C.c_size_t(8 * n))
        ok = self._live(name) and self.mode[name] != BROKEN
        if self.v == "2":      # FMI 2: one value per reference; arrays are scalars
            ok = ok and self._vr_ok(vrs, kind, False)
        self._check(f"get{fname}({name}, {vrs})", st, ok)

    def _set(self, name, vrs, kind, values):
        h = self._handle(name)
        fname, ctype = self._types(kind)
        n = len(vrs)
        arr = (C.c_uint32 * max(n, 1))(*vrs)
        if kind == "float":
            vals = (ctype * max(n, 1))(*[values[k % len(values)] for k in range(n)])
        elif kind == "int":
            vals = (ctype * max(n, 1))(*[int(x) if math.isfinite(x) and abs(x) < 2**31
                                         else -7 for x in values[:n]] + [0] * (n - len(
                                             values[:n])))
        else:
            vals = (ctype * max(n, 1))(*[bool(x == x and x) for x in values[:n]]
                                       + [False] * (n - len(values[:n])))
        if self.v == "2":
            st = self.fn(f"Set{fname}")(C.c_void_p(h), arr, C.c_size_t(n), vals)
        else:
            st = self.fn(f"Set{fname}")(C.c_void_p(h), arr, C.c_size_t(n), vals,
                                        C.c_size_t(n))
        ok = self._live(name) and self.mode[name] in (INSTANTIATED, INIT, STEP)
        if self.v == "2":
            ok = ok and self._vr_ok(vrs, kind, True)
        self._check(f"set{fname}({name}, {vrs})", st, ok)

    def _state_ptr(self, sname: str):
        if sname == "null":
            return None, None
        if sname == "garbage":
            return None, C.c_void_p(0x10)            # never dereferenced by a correct FMU
        if sname in self.states:
            return self.states[sname]
        if sname in self.freed_states:
            return None, self.freed_states[sname]
        return None, None

    def _get_state(self, name, new, target):
        h = self._handle(name)
        owner, ptr = (None, None) if target == "new" else self._state_ptr(target)
        box = C.c_void_p(ptr.value if ptr is not None else None)
        st = self.fn("GetFMUstate" if self.v == "2" else "GetFMUState")(C.c_void_p(h),
                                                                         C.byref(box))
        # a new state, or one of this instance's to overwrite; never a freed or foreign one
        may = self._live(name) and (ptr is None or ptr.value is None or owner == name)
        self._check(f"getFMUstate({name} -> {target})", st, may)
        if st == OK and box.value:
            if target in self.states and target != "new":
                del self.states[target]              # given back, overwritten (maybe moved)
            self.states[new] = (name, C.c_void_p(box.value))
            self.state_time[new] = self.time.get(name, 0.0)

    def _set_state(self, name, sname):
        h = self._handle(name)
        owner, ptr = self._state_ptr(sname)
        st = self.fn("SetFMUstate" if self.v == "2" else "SetFMUState")(C.c_void_p(h), ptr)
        self._check(f"setFMUstate({name}, {sname})", st,
                    self._live(name) and owner == name and self.mode[name] != BROKEN)
        if st == OK:
            self.time[name] = self.state_time.get(sname, self.time.get(name, 0.0))

    def _free_state(self, name, sname):
        h = self._handle(name)
        owner, ptr = self._state_ptr(sname)
        box = C.c_void_p(ptr.value if ptr is not None else None)
        st = self.fn("FreeFMUstate" if self.v == "2" else "FreeFMUState")(C.c_void_p(h),
                                                                           C.byref(box))
        self._check(f"freeFMUstate({name}, {sname})", st,
                    self._live(name) and (owner == name or ptr is None))
        if st == OK and sname in self.states:
            self.freed_states[sname] = self.states.pop(sname)[1]

    def _serialize(self, name, sname, bname, frac):
        h = self._handle(name)
        owner, ptr = self._state_ptr(sname)
        size = C.c_size_t()
        f = self.fn("SerializedFMUstateSize" if self.v == "2" else "SerializedFMUStateSize")
        st = f(C.c_void_p(h), ptr, C.byref(size))
        ours = self._live(name) and owner == name
        self._check(f"serializedFMUstateSize({name}, {sname})", st, ours)
        if st != OK:
            return
        n = int(size.value * frac)
        buf = (C.c_char * max(n, 1))()
        g = self.fn("SerializeFMUstate" if self.v == "2" else "SerializeFMUState")
        st = g(C.c_void_p(h), ptr, buf, C.c_size_t(n))
        self._check(f"serializeFMUstate({name}, {sname}, {n} of {size.value} bytes)", st,
                    ours and n >= size.value)
        if st == OK:
            self.blobs[bname] = bytes(buf)[:n]
            self.state_time[bname] = self.state_time.get(sname, 0.0)

    def _deserialize(self, name, bname, new):
        h = self._handle(name)
        rng = random.Random(hash((name, bname, new)) & 0xFFFF)
        if bname in self.blobs:
            data = self.blobs[bname]
            good = True
        elif bname == "cut" and self.blobs:
            data = next(iter(self.blobs.values()))[:-3]
            good = False
        else:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 200)))
            good = False
        box = C.c_void_p()
        buf = (C.c_char * max(len(data), 1)).from_buffer_copy(data or b"\0")
        f = self.fn("DeSerializeFMUstate" if self.v == "2" else "DeserializeFMUState")
        st = f(C.c_void_p(h), buf, C.c_size_t(len(data)), C.byref(box))
        self._check(f"deSerializeFMUstate({name}, {bname})", st, self._live(name) and good)
        if st == OK and box.value:
            self.states[new] = (name, C.c_void_p(box.value))
            self.state_time[new] = self.state_time.get(bname, 0.0)

    def _terminate(self, name):
        h = self._handle(name)
        st = self.fn("Terminate")(C.c_void_p(h))
        self._check(f"terminate({name})", st,
                    self._live(name) and self.mode[name] in (INIT, STEP))
        if st == OK:
            self.mode[name] = TERMINATED

    def _reset(self, name):
        h = self._handle(name)
        st = self.fn("Reset")(C.c_void_p(h))
        self._check(f"reset({name})", st, self._live(name))
        if st == OK:
            self.mode[name] = INSTANTIATED
            self.time[name] = 0.0

    def _other(self, name, k):
        """Functions a co-simulation FMU refuses or answers trivially, with a live or null
        instance: any defined status, never a crash."""
        h = C.c_void_p(self._handle(name))
        if self.v == "2":
            st = [lambda: self.fn("SetTime")(h, C.c_double(1.0)),
                  lambda: self.fn("EnterEventMode")(h),
                  lambda: self.fn("CancelStep")(h),
                  lambda: self.fn("GetRealStatus")(h, 2, C.byref(C.c_double())),
                  lambda: self.fn("GetStatus")(h, 0, C.byref(C.c_int())),
                  lambda: self.fn("SetDebugLogging")(h, 1, 0, None),
                  lambda: self.fn("GetBooleanStatus")(h, 3, C.byref(C.c_int())),
                  lambda: self.fn("CompletedIntegratorStep")(h, 1, C.byref(C.c_int()),
                                                             C.byref(C.c_int()))][k]()
        else:
            st = [lambda: self.fn("SetTime")(h, C.c_double(1.0)),
                  lambda: self.fn("EnterEventMode")(h),
                  lambda: self.fn("EnterStepMode")(h),
                  lambda: self.fn("EnterConfigurationMode")(h),
                  lambda: self.fn("ExitConfigurationMode")(h),
                  lambda: self.fn("SetDebugLogging")(h, True, 0, None),
                  lambda: self.fn("GetNumberOfContinuousStates")(h, C.byref(C.c_size_t())),
                  lambda: self.fn("GetNumberOfEventIndicators")(h, C.byref(C.c_size_t()))][k]()
        self._check(f"other #{k}({name})", st, True)

    def _free(self, name):
        if not self._live(name):
            return                                  # null: freeInstance(NULL) is a no-op
        self.fn("FreeInstance").restype = None
        self.fn("FreeInstance")(C.c_void_p(self.inst[name]))
        self.inst[name] = None
        for sname in [s for s, (owner, _p) in self.states.items() if owner == name]:
            self.freed_states[sname] = self.states.pop(sname)[1]   # freed with it

    def _free_all(self):
        for name in list(self.inst):
            self._free(name)
        live = self.lib.vcs_fuzz_live_blocks()
        if live != 0:
            raise Failure(f"after every instance was freed the FMU holds {live} blocks")


# -- processes -------------------------------------------------------------------------------
def sanitizer_env() -> dict:
    cc = os.environ.get("CC", "cc")
    asan = subprocess.run([cc, "-print-file-name=libasan.so"], capture_output=True,
                          text=True).stdout.strip()
    ubsan = subprocess.run([cc, "-print-file-name=libubsan.so"], capture_output=True,
                           text=True).stdout.strip()
    return dict(os.environ, LD_PRELOAD=f"{asan}:{ubsan}",
                ASAN_OPTIONS="detect_leaks=0:abort_on_error=0:halt_on_error=1:exitcode=86",
                UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1:exitcode=87",
                PYTHONPATH=f"{ROOT}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")


def child(info_file: str, seed: int, first: int, count: int, progress: str) -> int:
    info = json.loads(Path(info_file).read_text())
    runner = Runner(info)
    with open(progress, "w") as prog:
        for index in range(first, first + count):
            prog.write(f"start {index}\n")
            prog.flush()
            calls = sequence(seed, index, info)
            before = sum(runner.stats.values())
            try:
                runner.run(calls)
            except Failure as exc:
                prog.write(f"fail {index} {json.dumps(str(exc))}\n")
                prog.flush()
                try:
                    runner._free_all()
                except Failure:
                    pass
            prog.write(f"done {index} {sum(runner.stats.values()) - before}\n")
            prog.flush()
        prog.write(f"stats 0 {json.dumps(runner.stats)}\n")
    return 0


def fuzz(info: dict, work: Path, seed: int, seconds: float, out: Path | None,
         batch: int = 50, quiet: bool = False) -> dict:
    """Run sequences for ``seconds``; returns counts and the failures (each saved)."""
    env = sanitizer_env()
    info_file = work / f"fmu{info['fmi_version']}.json"
    t0 = time.monotonic()
    index, calls, sequences = 0, 0, 0
    failures: list[dict] = []
    stats: dict[str, int] = {}
    while time.monotonic() - t0 < seconds:
        progress = work / "progress.txt"
        proc = subprocess.run([sys.executable, __file__, "--child", str(info_file),
                               "--seed", str(seed), "--first", str(index), "--count",
                               str(batch), "--progress", str(progress)],
                              env=env, capture_output=True, text=True, timeout=600)
        lines = progress.read_text().splitlines() if progress.exists() else []
        started = None
        for ln in lines:
            word, k, *rest = ln.split(" ", 2)
            if word == "start":
                started = int(k)
            elif word == "done":
                sequences += 1
                calls += int(rest[0])
                started = None
            elif word == "stats":
                for key, c in json.loads(rest[0]).items():
                    stats[key] = stats.get(key, 0) + c
            elif word == "fail":
                failures.append(_failure(info, seed, int(k), json.loads(rest[0]), "", out))
        if proc.returncode != 0:
            k = started if started is not None else index
            failures.append(_failure(info, seed, k, f"process ended with {proc.returncode}",
                                     proc.stderr[-20000:], out))
            index = k + 1
        else:
            index += batch
        if not quiet:
            print(f"  [{time.monotonic() - t0:6.0f} s] FMI {info['fmi_version']}: "
                  f"{sequences} sequences, {calls} calls, {len(failures)} failures",
                  file=sys.stderr, flush=True)
    return {"sequences": sequences, "calls": calls, "failures": failures, "stats": stats,
            "seconds": time.monotonic() - t0}


def _failure(info, seed, index, why, stderr, out):
    rec = {"fmi_version": info["fmi_version"], "seed": seed, "index": index, "why": why,
           "sanitizer": stderr, "calls": sequence(seed, index, info)}
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / f"reproducer-{info['fmi_version']}-{seed}-{index}.json").write_text(
            json.dumps(rec, indent=1, default=str))
    return rec


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--fmi-version", choices=["2", "3"], default="2")
    p.add_argument("--joints", type=int, default=3)
    p.add_argument("--seconds", type=float, default=60.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", default="out/fmu_fuzz", help="work folder and reproducers")
    p.add_argument("--replay", default=None, help="run one reproducer again")
    p.add_argument("--child", default=None, help=argparse.SUPPRESS)
    p.add_argument("--first", type=int, default=0, help=argparse.SUPPRESS)
    p.add_argument("--count", type=int, default=1, help=argparse.SUPPRESS)
    p.add_argument("--progress", default=None, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.child:
        return child(a.child, a.seed, a.first, a.count, a.progress)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.replay:
        rec = json.loads(Path(a.replay).read_text())
        info = build(out, rec["fmi_version"], a.joints)
        proc = subprocess.run([sys.executable, __file__, "--child",
                               str(out / f"fmu{info['fmi_version']}.json"), "--seed",
                               str(rec["seed"]), "--first", str(rec["index"]), "--count", "1",
                               "--progress", str(out / "progress.txt")],
                              env=sanitizer_env())
        print((out / "progress.txt").read_text())
        return proc.returncode
    info = build(out, a.fmi_version, a.joints)
    res = fuzz(info, out, a.seed, a.seconds, out)
    print(f"FMI {a.fmi_version}: {res['sequences']} sequences ({res['calls']} calls) in "
          f"{res['seconds']:.0f} s, {len(res['failures'])} failures"
          + (f"; reproducers in {out}" if res["failures"] else ""))
    by_status = {}
    for key, c in res["stats"].items():
        status = int(key.rsplit(" ", 1)[1])
        by_status[status] = by_status.get(status, 0) + c
    names = ["OK", "Warning", "Discard", "Error", "Fatal"]
    print("  statuses: " + ", ".join(f"{names[k]} {c}" for k, c in sorted(by_status.items())))
    for f in res["failures"][:20]:
        print(f"  sequence {f['index']}: {f['why']}")
    return 1 if res["failures"] else 0


if __name__ == "__main__":
    sys.exit(main())
