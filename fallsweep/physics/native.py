"""Native CPU backend: the MJX path's physics in MuJoCo C (float64), lanes across threads.

``rollouts_native(static, model, inputs, n_steps, head, torso)`` returns what
fallsweep.physics.batch.rollouts returns for the same batched FallInputs (same keys, shapes and
meaning, NumPy arrays), computed by a C library (fallsweep/native/fallsweep_native.c, built at
first use) that steps each fall with MuJoCo C exactly as fallsweep.physics.dynamics.mjx_step
does with MJX: mj_fwdPosition -> mj_fwdVelocity -> the seed's laws (passive.py, contact.py,
dynamics.applied_forces, ported to C) -> mj_fwdAcceleration -> the linearly implicit Euler step.

* Per-fall model fields (BodyFields: statures and masses) are applied to one copy of the
  ``mujoco.MjModel`` per distinct body, as ``batch.with_body`` does to the mjx.Model.
* The initial state (``batch.initial_data``: settle onto the start surface) is computed in
  float64 with mj_kinematics.
* Reductions: the C code advances all lanes ``block`` steps, writing the per-step quantities
  that ``reductions.update`` consumes (pre-step state, as in ``batch.rollout``); a jitted JAX
  function folds each block into the carry (the same ``reductions.update``, float32 as on the
  MJX path), and ``reductions.finalize`` makes the results.

Agreement (tests/test_native.py, bench/cpu_backend.py): against reference_c.CStepper (MuJoCo C
+ the JAX laws, float64) max |qpos| difference 1e-12 over 0.2 s of contacts, push and drive
(tested < 1e-8); against MJX run in float64 (jax x64) head peaks to 5e-8 and final positions to
1e-7 m over 1.5 s falls.  Against the float32 MJX path single falls separate after impacts
(float32 rounding, chaotic contacts); distributions agree.

Threads: ``threads`` (default: all cores of the process's affinity) pthreads take lanes in turn;
each lane advances a whole block before the next is taken.  Speed (bench/RESULTS.md): about
40 k steps per CPU second on the 2-core development VM, 2.8x mujoco.rollout at equal CPU time.
"""

from __future__ import annotations

from fallsweep import _jaxenv  # noqa: F401

import copy
import ctypes
import functools
import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from fallsweep import native as native_lib
from fallsweep.body.contacts import DAMPING_CAP
from fallsweep.physics import contact as contact_mod
from fallsweep.physics import passive
from fallsweep.physics import reductions as red
from fallsweep.physics.dynamics import N_HINGE, Static

NVMAX = 64      # fallsweep_native.c
NPMAX = 32
G = 15
BODY_FIELDS = ("body_pos", "body_ipos", "body_mass", "body_inertia", "geom_pos", "geom_size")


# ------------------------------------------------------------------------------- layouts

def _flat_fields(nt, prefix=""):
    """(name, value) of the leaves of nested NamedTuples, names joined by '_'."""
    for name, v in zip(nt._fields, nt):
        if isinstance(v, tuple) and hasattr(v, "_fields"):
            yield from _flat_fields(v, f"{prefix}{name}_")
        else:
            yield f"{prefix}{name}", v


def _lane_spec(inputs):
    """[(name, size or None for a scalar)] of the per-fall parameter struct ``fs_lane``."""
    spec = []
    for tree in (inputs.params, inputs.ctrl):
        for name, v in _flat_fields(tree):
            shape = np.shape(v)[1:]
            spec.append((name, None if shape == () else int(np.prod(shape))))
    return tuple(spec)


_STATIC_SPEC = (
    # (name, C type, count or None)
    ("nv", "int", None), ("nq", "int", None), ("nbody", "int", None), ("npair", "int", None),
    ("head", "int", None), ("n_plat_dirs", "int", None), ("n_rail_dirs", "int", None),
    ("geom_ids", "int", G), ("body_ids", "int", G), ("pairs", "int", 2 * NPMAX),
    ("law_kind", "int", N_HINGE), ("n_terms", "int", N_HINGE), ("n_vars", "int", N_HINGE),
    ("var_idx", "int", 3 * N_HINGE), ("var_deg", "int", 3 * N_HINGE),
    ("is_linear", "int", N_HINGE), ("n_poly", "int", N_HINGE),
    ("dt", "double", None), ("dof_mask", "double", G * NVMAX),
    ("term_sign", "double", 3 * N_HINGE), ("term_expa", "double", 3 * N_HINGE),
    ("term_b", "double", 9 * N_HINGE), ("poly", "double", 8 * N_HINGE),
    ("zero_offset", "double", N_HINGE),
    ("rad2deg", "double", None), ("deg", "double", None), ("exp_arg_max", "double", None),
    ("stop_factor", "double", None), ("stop_stiffness", "double", None),
    ("stop_floor", "double", None), ("stop_width_deg", "double", None),
    ("damping_cap", "double", None), ("v_eps", "double", None),
    ("half_pi", "double", None), ("two_pi", "double", None),
)


def _c_struct(name, fields):
    lines = [f"  {ct} {n}{'' if k is None else f'[{k}]'};" for n, ct, k in fields]
    return "typedef struct {\n" + "\n".join(lines) + f"\n}} {name};\n"


def structs_source(lane_spec) -> str:
    return (_c_struct("fs_static", _STATIC_SPEC)
            + _c_struct("fs_lane", [(n, "double", k) for n, k in lane_spec]))


@functools.lru_cache(maxsize=None)
def _static_ctype():
    ct = {"int": ctypes.c_int, "double": ctypes.c_double}
    return type("fs_static", (ctypes.Structure,),
                {"_fields_": [(n, ct[t] if k is None else ct[t] * k) for n, t, k in _STATIC_SPEC]})


def _law_tables():
    """Per-DoF description of passive._nonlinear: kind (0 linear, 1 exp, 2 poly), exp terms
    (sign, exp(a), b over up to 3 variables), the variables (DoF index, degrees?) and the
    polynomial coefficients."""
    t = dict(law_kind=np.zeros(N_HINGE, int), n_terms=np.zeros(N_HINGE, int),
             n_vars=np.zeros(N_HINGE, int), var_idx=np.zeros((N_HINGE, 3), int),
             var_deg=np.zeros((N_HINGE, 3), int), n_poly=np.zeros(N_HINGE, int),
             term_sign=np.zeros((N_HINGE, 3)), term_expa=np.zeros((N_HINGE, 3)),
             term_b=np.zeros((N_HINGE, 3, 3)), poly=np.zeros((N_HINGE, 8)))

    def exp_law(i, terms, vars_, deg):
        t["law_kind"][i] = 1
        t["n_terms"][i] = len(terms)
        t["n_vars"][i] = len(vars_)
        t["var_idx"][i, :len(vars_)] = vars_
        t["var_deg"][i, :len(vars_)] = int(deg)
        for j, (sign, a, b) in enumerate(terms):
            t["term_sign"][i, j] = sign
            t["term_expa"][i, j] = float(np.exp(a))
            t["term_b"][i, j, :len(b)] = b

    for i in passive._I_SFLEX:
        exp_law(i, passive.SHOULDER_FLEXION_TERMS, [i], False)
    for i in passive._I_ELBOW:
        exp_law(i, passive.ELBOW_TERMS, [i], False)
    for k, i in enumerate(passive._I_HIP):
        exp_law(i, passive.HIP_TERMS, [i, passive._I_HIP_KNEE[k]], True)
    for k, i in enumerate(passive._I_KNEE):
        exp_law(i, passive.KNEE_TERMS,
                [passive._I_KNEE_ANKLE[k], i, passive._I_KNEE_HIP[k]], True)
    for i in passive._I_SABD:
        t["law_kind"][i] = 2
        t["n_vars"][i] = 1
        t["var_idx"][i, 0] = i
        c = passive.SHOULDER_ABDUCTION_POLY
        t["n_poly"][i] = len(c)
        t["poly"][i, :len(c)] = c
    return t


def make_static(static: Static, mj_model, head: int):
    s = _static_ctype()()
    pairs = np.asarray(static.pairs, int).reshape(-1, 2)
    if len(pairs) > NPMAX or mj_model.nv > NVMAX or len(static.geom_ids) != G:
        raise ValueError("native backend: model too large for the compiled limits")
    vals = dict(nv=mj_model.nv, nq=mj_model.nq, nbody=mj_model.nbody, npair=len(pairs), head=head,
                n_plat_dirs=contact_mod._N_PLATFORM_DIRS, n_rail_dirs=contact_mod._N_RAIL_DIRS,
                geom_ids=static.geom_ids, body_ids=static.body_ids,
                pairs=np.pad(pairs.reshape(-1), (0, 2 * NPMAX - pairs.size)),
                is_linear=passive._IS_LINEAR.astype(int), dt=float(mj_model.opt.timestep),
                zero_offset=passive.ZERO_OFFSET_NM, rad2deg=passive._RAD2DEG, deg=passive.DEG,
                exp_arg_max=passive.EXP_ARG_MAX, stop_factor=passive.STOP_FACTOR,
                stop_stiffness=passive.STOP_STIFFNESS_NM_PER_DEG, stop_floor=passive.STOP_FLOOR_NM,
                stop_width_deg=passive.STOP_WIDTH_DEG, damping_cap=DAMPING_CAP,
                v_eps=contact_mod.V_EPS, half_pi=float(np.pi / 2), two_pi=float(2 * np.pi))
    mask = np.zeros((G, NVMAX))
    mask[:, :mj_model.nv] = np.asarray(static.dof_mask)
    vals["dof_mask"] = mask
    vals.update(_law_tables())
    for name, _, k in _STATIC_SPEC:
        v = vals[name]
        if k is None:
            setattr(s, name, v)
        else:
            arr = np.asarray(v).reshape(-1)
            assert arr.size == k, name
            getattr(s, name)[:] = arr.tolist()
    return s


def pack_lanes(inputs, lane_spec) -> np.ndarray:
    """(B, n) float64 per-fall parameters in the order of ``fs_lane``."""
    cols = []
    for tree in (inputs.params, inputs.ctrl):
        for name, v in _flat_fields(tree):
            a = np.asarray(v, np.float64)
            cols.append(a.reshape(a.shape[0], -1))
    return np.ascontiguousarray(np.concatenate(cols, axis=1))


# ------------------------------------------------------------------------------- stepping

def _take(tree, i):
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[i], tree)


class NativeBatch:
    """A batch of falls stepped by the C library; state lives in one ``mujoco.MjData`` per lane.

    ``inputs``: batched FallInputs (leading axis = falls), as Scenario.inputs builds them."""

    R_FIELDS = (("t", 1), ("env_force", G), ("env_depth", G), ("floor_depth", G),
                ("self_force", G), ("com_pos", 3 * G), ("com_vel", 3 * G), ("ang_vel", 3 * G),
                ("head_xmat", 9))

    def __init__(self, static: Static, model, inputs, head: int, threads: int | None = None):
        self.static = static
        base = model.mj_model if hasattr(model, "mj_model") else model
        self.n = int(np.shape(inputs.qpos)[0])
        lane_spec = _lane_spec(inputs)
        self.lib = native_lib.load(structs_source(lane_spec))
        self.c_static = make_static(static, base, head)
        if self.lib.fs_static_size() != ctypes.sizeof(self.c_static):
            raise RuntimeError("native backend: fs_static layout mismatch")
        self.lanes = pack_lanes(inputs, lane_spec)
        if self.lib.fs_lane_size() != self.lanes.shape[1] * 8:
            raise RuntimeError("native backend: fs_lane layout mismatch")
        self.threads = int(threads or len(os.sched_getaffinity(0)))
        self.rsize = self.lib.fs_record_size()
        assert self.rsize == sum(k for _, k in self.R_FIELDS)
        # one MjModel per distinct body (BodyFields), as batch.with_body does to the mjx.Model
        body = inputs.body
        models, self.models, self.datas = {}, [], []
        g = np.asarray(static.geom_ids)
        for i in range(self.n):
            fields = [np.asarray(getattr(body, f)[i], np.float64) for f in BODY_FIELDS]
            key = b"".join(f.tobytes() for f in fields)
            if key not in models:
                mm = copy.copy(base)
                for f, v in zip(BODY_FIELDS, fields):
                    getattr(mm, f)[:] = v
                models[key] = mm
            mm = models[key]
            d = mujoco.MjData(mm)
            d.qpos[:] = np.asarray(inputs.qpos[i], np.float64)
            d.qvel[:] = np.asarray(inputs.qvel[i], np.float64)
            # batch.initial_data: lowest point of the ellipsoids onto the start surface
            mujoco.mj_kinematics(mm, d)
            xmat = d.geom_xmat[g].reshape(-1, 3, 3)
            sz = np.sqrt(np.einsum("gj,gj->g", xmat[:, 2, :] ** 2, mm.geom_size[g] ** 2))
            lowest = np.min(d.geom_xpos[g][:, 2] - sz)
            d.qpos[2] += (float(inputs.start_z[i]) - lowest) * float(inputs.settle[i])
            d.time = 0.0
            self.models.append(mm)
            self.datas.append(d)
        self._mptr = (ctypes.c_void_p * self.n)(*[m._address for m in self.models])
        self._dptr = (ctypes.c_void_p * self.n)(*[d._address for d in self.datas])

    def step(self, n_steps: int, record: bool = True):
        """Advance every lane ``n_steps``; returns the (B, n_steps, R) float32 per-step record
        (pre-step state, fields R_FIELDS) or None."""
        rec = np.empty((self.n, n_steps, self.rsize), np.float32) if record else None
        rc = self.lib.fs_run(ctypes.addressof(self.c_static), self.lanes.ctypes.data,
                             ctypes.addressof(self._mptr), ctypes.addressof(self._dptr),
                             self.n, int(n_steps), self.threads,
                             None if rec is None else rec.ctypes.data)
        if rc != 0:
            raise RuntimeError(f"native backend: fs_run failed ({rc})")
        return rec

    def forces(self, lane: int):
        """dynamics.applied_forces of one lane at its current state (no step): generalized
        forces (nv,), body wrenches (nbody, 6), K and C (nv, nv) and the record (R,)."""
        m, d = self.models[lane], self.datas[lane]
        nv = m.nv
        K, C = np.zeros((nv, nv)), np.zeros((nv, nv))
        rec = np.zeros(self.rsize, np.float32)
        lanes = self.lanes[lane:lane + 1].copy()
        self.lib.fs_forces(ctypes.addressof(self.c_static), lanes.ctypes.data, m._address,
                           d._address, K.ctypes.data, C.ctypes.data, rec.ctypes.data)
        return d.qfrc_applied.copy(), d.xfrc_applied.copy(), K, C, rec

    @property
    def qpos(self):
        return np.array([d.qpos for d in self.datas])

    @property
    def qvel(self):
        return np.array([d.qvel for d in self.datas])

    @property
    def time(self):
        return np.array([d.time for d in self.datas])

    def split(self, rec):
        """Dict of the record's fields, shaped (B, K, ...)."""
        out, o = {}, 0
        B, K = rec.shape[:2]
        for name, k in self.R_FIELDS:
            a = rec[:, :, o:o + k]
            o += k
            out[name] = a[..., 0] if k == 1 else (a.reshape(B, K, G, 3) if k == 3 * G else
                                                   a.reshape(B, K, 3, 3) if k == 9 else a)
        return out


# ------------------------------------------------------------------------------- reductions

@functools.partial(jax.jit, static_argnames=("n", "n36"))
def _carry0(n: int, n36: int):
    c = red.init(n36)
    return jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (n,) + a.shape), c)


@functools.partial(jax.jit, static_argnames=("head", "pelvis", "n15", "n36"))
def _reduce_block(carry, rec, valid, dt, head: int, pelvis: int, n15: int, n36: int):
    """Fold a (B, K, R) record block into the carries with reductions.update (steps with
    valid = False leave the carry as it is)."""
    B, K = rec.shape[:2]
    t = rec[..., 0]
    o = 1
    ef, ed, fd = rec[..., o:o + G], rec[..., o + G:o + 2 * G], rec[..., o + 2 * G:o + 3 * G]
    o += 4 * G                                   # self_force is not reduced
    cp = rec[..., o:o + 3 * G].reshape(B, K, G, 3)
    cv = rec[..., o + 3 * G:o + 6 * G].reshape(B, K, G, 3)
    av = rec[..., o + 6 * G:o + 9 * G].reshape(B, K, G, 3)
    hx = rec[..., o + 9 * G:o + 9 * G + 9].reshape(B, K, 3, 3)

    def lane(c, t, ef, ed, fd, cp, cv, av, hx):
        def body(c, x):
            ok, t, ef, ed, fd, cp, cv, av, hx = x
            c2 = red.update(c, t, dt, head, pelvis, ef, ed, fd, cp, cv, av, hx, n15, n36)
            return jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), c2, c), None
        c, _ = jax.lax.scan(body, c, (valid, t, ef, ed, fd, cp, cv, av, hx))
        return c

    return jax.vmap(lane)(carry, t, ef, ed, fd, cp, cv, av, hx)


@jax.jit
def _finalize(carry, t_end, qpos, xipos, torso_xmat):
    return jax.vmap(red.finalize)(carry, t_end, qpos, xipos, torso_xmat)


def _fold(nb: NativeBatch, static: Static, n_steps: int, head: int, block: int,
          every: int | None = None, after_piece=None):
    """Step every lane ``n_steps`` and fold the per-step records into the reduction carries,
    in blocks of exactly ``block`` steps (the last one padded, its padding masked).  Within a
    block the physics is stepped ``every`` steps at a time (default: the whole block) and
    ``after_piece(record)`` is called after each piece; how the steps are cut does not change
    the C stepping (tests/test_native.py), and the blocks are the same whatever ``every``, so
    the reductions are bit for bit the same."""
    n15, n36 = red.hic_windows(float(static.dt))
    dt = jnp.float32(static.dt)
    block = max(1, min(int(block), int(n_steps)))
    every = block if every is None else max(1, int(every))
    carry = _carry0(nb.n, n36)
    done = 0
    while done < n_steps:
        k_block = min(block, n_steps - done)
        pieces, filled = [], 0
        while filled < k_block:
            k = min(every, k_block - filled)
            pieces.append(nb.step(k))
            filled += k
            if after_piece is not None:
                after_piece(pieces[-1])
        rec = pieces[0] if len(pieces) == 1 else np.concatenate(pieces, axis=1)
        if k_block < block:
            rec = np.concatenate([rec, np.zeros((nb.n, block - k_block, nb.rsize), np.float32)],
                                 axis=1)
        carry = _reduce_block(carry, rec, np.arange(block) < k_block, dt, head, 0, n15, n36)
        done += k_block
    return carry


def _results(nb: NativeBatch, static: Static, carry, torso: int) -> dict:
    b = np.asarray(static.body_ids)
    xipos = np.array([d.xipos[b] for d in nb.datas])
    torso_xmat = np.array([d.xmat[b[torso]].reshape(3, 3) for d in nb.datas])
    t_end = nb.time
    res = _finalize(carry, t_end.astype(np.float32), nb.qpos.astype(np.float32),
                    xipos.astype(np.float32), torso_xmat.astype(np.float32))
    out = {k: np.asarray(v) for k, v in res.items()}
    out["time_end"] = t_end.astype(np.float32)
    return out


def rollouts_native(static: Static, model, inputs, n_steps: int, head: int, torso: int,
                    threads: int | None = None, block: int = 200) -> dict:
    """A chunk of falls on the native backend; the dict of batch.rollouts (NumPy arrays)."""
    nb = NativeBatch(static, model, inputs, head, threads)
    return _results(nb, static, _fold(nb, static, n_steps, head, block), torso)


def rollouts_native_recorded(static: Static, model, inputs, n_steps: int, head: int,
                             torso: int, lane: int, every: int, threads: int | None = None,
                             block: int = 200):
    """``rollouts_native`` plus the trajectory of one lane every ``every`` steps (replay):
    the same blocks of ``block`` steps (so bit for bit the same reductions), stepped ``every``
    steps at a time.  Returns (results dict, trajectory dict of NumPy arrays: time_s, qpos,
    qvel after each piece with the initial state first, and the per-step record fields of the
    last step of each piece)."""
    nb = NativeBatch(static, model, inputs, head, threads)
    times, qs, vs, recs = [0.0], [nb.qpos[lane].copy()], [nb.qvel[lane].copy()], []

    def keep(rec):
        times.append(float(nb.time[lane]))
        qs.append(nb.qpos[lane].copy())
        vs.append(nb.qvel[lane].copy())
        recs.append(rec[lane, -1])

    out = _results(nb, static, _fold(nb, static, n_steps, head, block, every, keep), torso)
    fields = nb.split(np.stack(recs)[None])            # (1, T, R)
    tr = {"time_s": np.asarray(times), "qpos": np.stack(qs), "qvel": np.stack(vs)}
    names = {"com_pos": "xipos", "com_vel": "com_vel", "ang_vel": "ang_vel",
             "head_xmat": "head_xmat", "env_force": "env_force_N", "env_depth": "env_depth_m",
             "self_force": "self_force_N", "floor_depth": "floor_depth_m"}
    for src, dst in names.items():
        a = fields[src][0]
        tr[dst] = np.concatenate([a[:1], a])             # t = 0 shows the first piece's values
    return out, tr
