"""Articulatory actions -> skin deformation (the "rigs" of the reference-library simulator).

An *action rig* turns the articulatory parameter curves of :mod:`app.model.studio.articulation`
(``(T, P)`` with ``P = len(PARAMETERS)``) into skin vertex positions ``(T, n, 3)`` mm for one
person's neutral skin. Two rigs share one interface (:class:`ActionRig`):

* :class:`TemplateRig` for the built-in template: one smooth per-vertex deformation field per lip
  action (protrusion, rounding, spreading, compression, lower-lip tuck, upper-lip raise), built
  from the template's lip regions and feature points; the jaw opens through the template's own
  jaw model (``JawModel.transform`` blended by ``JawModel.weights``); lip closure is applied last
  and is exact: at ``lip_close >= 0.9`` the inner lip contours meet whatever the jaw does (the upper
  lip travels ``UPPER_SHARE`` of the gap, the lower lip the rest).
* :class:`app.model.studio.arkit_rig.ArkitRig` for the ICT Face Model: the same parameters drive
  ARKit-named expression shapes (``jawOpen``, ``mouthClose``, ``mouthFunnel``, ``mouthPucker``,
  ``mouthPress_L/R``, ``mouthStretch_L/R``, ``mouthRollLower``, ``mouthUpperUp_L/R`` ...)
  through a data table.

The tongue parameters do not move the skin; :func:`posed_tongue` bends the tongue part.
Coordinates: mm, x to the person's left, y up, z forward.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from app.model.studio.articulation import PARAMETERS

_P = {p: i for i, p in enumerate(PARAMETERS)}
UPPER_SHARE = 0.35                 # share of the lip gap the upper lip travels on closure
CLOSURE_RANGE = (0.0, 0.9)         # lip_close below: no effect; above: the lips touch
CLOSURE_EASE = (0.4, 0.5)          # shares of the range over which the closing eases in / out
CONTACT_FROM = 0.95                # closure share from which the soft lips touch and flatten

# Lip action fields of the built-in template, mm at activation 1 (see TemplateRig).
LIP_ACTIONS = ("lip_press", "protrude", "round", "spread_l", "spread_r", "lip_tuck",
               "upper_raise_l", "upper_raise_r")


def _fp(template, names: tuple[str, ...]) -> np.ndarray | None:
    fps = getattr(template, "feature_points", {}) or {}
    for n in names:
        if n in fps:
            return np.asarray(template.vertices[int(fps[n])], dtype=float)
    return None


def _region(template, name: str) -> np.ndarray:
    r = (getattr(template, "regions", {}) or {}).get(name)
    return np.asarray(r if r is not None else [], dtype=np.int64)


@dataclass
class MouthFrame:
    """Rest geometry of the mouth of one skin: centre (3,), half width (mm), inner contours."""

    centre: np.ndarray
    half_width: float
    upper_inner: np.ndarray        # vertex indices, sorted by x
    lower_inner: np.ndarray

    @classmethod
    def of(cls, template, skin: np.ndarray | None = None) -> MouthFrame:
        v = np.asarray(template.vertices if skin is None else skin, dtype=float)
        iu = _region(template, "inner_lip_upper")
        il = _region(template, "inner_lip_lower")
        if iu.size < 3 or il.size < 3:
            raise ValueError(f"template {getattr(template, 'name', '?')!r} lacks the regions "
                             "'inner_lip_upper' / 'inner_lip_lower' that lip closure needs")
        iu = iu[np.argsort(v[iu, 0], kind="stable")]
        il = il[np.argsort(v[il, 0], kind="stable")]
        cl, cr = _fp(template, ("8.3",)), _fp(template, ("8.4",))
        if cl is None or cr is None:
            both = np.concatenate([iu, il])
            cl, cr = v[both[np.argmax(v[both, 0])]], v[both[np.argmin(v[both, 0])]]
        if skin is not None:
            fps = template.feature_points
            if "8.3" in fps and "8.4" in fps:
                cl, cr = v[fps["8.3"]], v[fps["8.4"]]
        centre = 0.5 * (cl + cr)
        centre[1] = 0.5 * (v[iu, 1].mean() + v[il, 1].mean())
        return cls(centre=centre, half_width=float(abs(cl[0] - cr[0]) / 2), upper_inner=iu,
                   lower_inner=il)


def mouth_measures(skin: np.ndarray, template, neutral: np.ndarray | None = None,
                   mouth: MouthFrame | None = None) -> dict[str, np.ndarray]:
    """Lip aperture and mouth width of skin frames ``(T, n, 3)`` (or one ``(n, 3)``), mm.

    ``aperture``: vertical distance of the inner lip contours at the middle of the mouth (FP
    2.2 above 2.3; without those FPs the mean over the central third of the inner contours),
    clipped at 0; ``width``: distance between
    the mouth corners (FP 8.3 / 8.4, or the inner contour ends); ``protrusion``: forward position
    of the outer lip midpoints (FP 8.1 / 8.2) relative to ``neutral`` (n, 3) (default: the
    template's rest skin).
    """
    s = np.asarray(skin, dtype=float)
    one = s.ndim == 2
    if one:
        s = s[None]
    rest = np.asarray(template.vertices if neutral is None else neutral, dtype=float)
    mouth = mouth or MouthFrame.of(template, rest)
    mx, hw = mouth.centre[0], mouth.half_width
    cu = mouth.upper_inner[np.abs(rest[mouth.upper_inner, 0] - mx) <= hw / 3]
    clo = mouth.lower_inner[np.abs(rest[mouth.lower_inner, 0] - mx) <= hw / 3]
    if cu.size == 0 or clo.size == 0:
        cu, clo = mouth.upper_inner, mouth.lower_inner
    fps = template.feature_points
    if "2.2" in fps and "2.3" in fps:
        aperture = np.clip(s[:, fps["2.2"], 1] - s[:, fps["2.3"], 1], 0.0, None)
    else:
        aperture = np.clip(s[:, cu, 1].mean(1) - s[:, clo, 1].mean(1), 0.0, None)
    if "8.3" in fps and "8.4" in fps:
        width = np.linalg.norm(s[:, fps["8.3"]] - s[:, fps["8.4"]], axis=1)
    else:
        ends = np.concatenate([mouth.upper_inner[[0, -1]]])
        width = np.linalg.norm(s[:, ends[0]] - s[:, ends[1]], axis=1)
    mids = [fps[k] for k in ("8.1", "8.2") if k in fps] or list(cu[:1]) + list(clo[:1])
    protrusion = (s[:, mids, 2] - rest[mids, 2][None]).mean(1)
    out = {"aperture": aperture, "width": width, "protrusion": protrusion}
    return {k: (v[0] if one else v) for k, v in out.items()}


def closure_amount(lip_close: np.ndarray) -> np.ndarray:
    """Share of the lip gap closed for a ``lip_close`` position: 0 up to ``CLOSURE_RANGE[0]``
    (weak leakage from neighbouring bilabials has no effect), easing in (quadratic over the
    first ``CLOSURE_EASE[0]`` of the range), linear, then easing out over the last
    ``CLOSURE_EASE[1]`` (the soft lips decelerate as they meet) to 1 at ``CLOSURE_RANGE[1]``,
    where they touch (a bilabial's target lies beyond contact, see :func:`contact_force`)."""
    lo, hi = CLOSURE_RANGE
    k1, k2 = CLOSURE_EASE
    m = 2.0 / (2.0 - k1 - k2)                  # slope of the linear part
    n = np.clip((np.asarray(lip_close, dtype=float) - lo) / (hi - lo), 0.0, 1.0)
    top = 1.0 - m * (1.0 - n) ** 2 / (2.0 * max(k2, 1e-9))
    return np.where(n < k1, m * n * n / (2.0 * k1),
                    np.where(n > 1.0 - k2, top, m * (n - 0.5 * k1)))


def contact_force(lip_close: np.ndarray) -> np.ndarray:
    """0..1: how firmly the lips are pressed together: a smoothstep of the closure (see
    :func:`closure_amount`) from ``CONTACT_FROM`` (the soft lips start to touch and flatten)
    to 1 (closed, ``lip_close`` at ``CLOSURE_RANGE[1]`` or past it)."""
    x = np.clip((closure_amount(lip_close) - CONTACT_FROM) / (1.0 - CONTACT_FROM), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


class ActionRig:
    """Interface: ``apply(neutral, params, asymmetry=0.0, vertices=None) -> (T, n, 3)`` skin in
    mm (``(T, m, 3)`` for the ``vertices`` (m,) indices only, when given)."""

    name = "rig"

    def apply(self, neutral: np.ndarray, params: np.ndarray, *, asymmetry: float = 0.0,
              vertices: np.ndarray | None = None) -> np.ndarray:
        raise NotImplementedError


# ------------------------------------------------------------------------------ template rig
@dataclass
class TemplateRig(ActionRig):
    """Deformation fields on a template with lip regions and a jaw model (the built-in head).

    ``fields`` maps each name of ``LIP_ACTIONS`` to an ``(n, 3)`` displacement (mm) at activation
    1, computed once from the rest template; for a person the fields are scaled by the ratio of
    the person's mouth width to the template's.
    """

    template: object
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    name: str = "template"

    def __post_init__(self):
        if not self.fields:
            self.fields = lip_action_fields(self.template)
        t = self.template
        self._mouth = MouthFrame.of(t)
        self._close_u, self._close_l = _closure_weights(t, self._mouth)
        self._close_geo = _closure_weights(t, self._mouth, parts=True)
        self._jaw_w = np.asarray(t.jaw.weights, dtype=float)
        self._roll = lip_roll_geometry(t, self._mouth)
        self._rigid = (RIGID_VERMILION * self._roll.tallest(True),
                       RIGID_VERMILION * self._roll.tallest(False))
        self._close_rigid = _closure_weights_rolled(self._close_geo, *self._rigid)
        self._tuck_drop = _incisal_drop(t, self._mouth)
        dx = np.abs(np.asarray(t.vertices, dtype=float)[:, 0] - self._mouth.centre[0]) \
            / max(self._mouth.half_width, 1e-6)
        x = np.clip((dx - LATERAL_CONTACT[0]) / (LATERAL_CONTACT[1] - LATERAL_CONTACT[0]), 0, 1)
        self._lateral = x * x * (3.0 - 2.0 * x)                             # (n,) 0 centre .. 1

    def _stretch_roll(self, skin: np.ndarray, params: np.ndarray, close: np.ndarray,
                      scale: float, sel: np.ndarray) -> np.ndarray:
        """(T, 2) stretch-roll activations of the upper / lower lip: lips closing over a gap
        at the middle of the mouth (the gap the jaw and the lip actions leave) wider than their
        slack bridges (``LIP_SLACK_MM``) are pulled taut and roll in, the more the wider
        (``excess ** 2 / STRETCH_MM`` mm, times the closure, shared like the closing gap)."""
        fps = self.template.feature_points
        if "2.2" not in fps or "2.3" not in fps or not len(self._roll.index):
            return np.zeros((len(params), 2))
        iu, il = fps["2.2"], fps["2.3"]
        pu, pl = np.searchsorted(sel, [iu, il])          # ``skin`` holds the vertices ``sel``
        gap = np.empty(len(params))
        for k in range(len(params)):
            if close[k] <= 0:
                gap[k] = 0.0
                continue
            m = np.asarray(self.template.jaw.transform(float(params[k, _P["jaw"]])))
            pts = skin[k, [pu, pl]]
            moved = pts + self._jaw_w[[iu, il], None] * (pts @ m[:3, :3].T + m[:3, 3] - pts)
            gap[k] = max(moved[0, 1] - moved[1, 1], 0.0)
        excess = np.clip(gap - LIP_SLACK_MM * scale, 0.0, None)
        bridged = close * excess ** 2 / (STRETCH_MM * scale)                  # (T,) mm
        tall_u = max(ROLL_SHARE[0] * self._roll.tallest(True) * scale, 1e-6)
        tall_l = max(ROLL_SHARE[1] * self._roll.tallest(False) * scale, 1e-6)
        return np.clip(np.stack([UPPER_SHARE * bridged / tall_u,
                                 (1 - UPPER_SHARE) * bridged / tall_l], axis=1), 0.0, 1.0)

    def _lip_rise(self, skin: np.ndarray, neutral: np.ndarray, sel: np.ndarray,
                  jaw: list[np.ndarray]) -> np.ndarray:
        """(T, n_l) mm: how far each vertex of the lip roll lies above (+) or below its lip's
        inner contour in the frames ``skin`` (T, m, 3) of the vertices ``sel``, with the lip
        actions applied (rounding and spreading reshape the lips) and the jaw opened by the
        frames' ``jaw`` transforms (4, 4) (the middle of the upper lip follows the jaw a little)."""
        roll = self._roll
        if not len(roll.index):
            return np.zeros((len(skin), 0))
        iu_g, il_g = self._mouth.upper_inner, self._mouth.lower_inner
        iu, il = np.searchsorted(sel, iu_g), np.searchsorted(sel, il_g)
        pos = np.searchsorted(sel, roll.index)
        xu, xl, x = neutral[iu_g, 0], neutral[il_g, 0], neutral[roll.index, 0]
        w = self._jaw_w[sel][:, None]
        out = np.empty((len(skin), len(roll.index)))
        for k in range(len(skin)):
            m = jaw[k]
            s = skin[k] + w * (skin[k] @ m[:3, :3].T + m[:3, 3] - skin[k])
            line = np.where(roll.upper, np.interp(x, xu, s[iu, 1]), np.interp(x, xl, s[il, 1]))
            out[k] = s[pos, 1] - line
        return out

    def apply(self, neutral: np.ndarray, params: np.ndarray, *, asymmetry: float = 0.0,
              vertices: np.ndarray | None = None) -> np.ndarray:
        """Skin ``(T, n, 3)`` for a person's ``neutral`` ``(n, 3)`` and ``params`` ``(T, P)``;
        with ``vertices`` (m,) indices only those, ``(T, m, 3)`` (the same values, computed on
        a small part of the skin: for measuring)."""
        neutral = np.asarray(neutral, dtype=float)
        params = np.atleast_2d(np.asarray(params, dtype=float))
        mouth = MouthFrame.of(self.template, neutral)
        scale = mouth.half_width / max(self._mouth.half_width, 1e-6)
        a = float(np.clip(asymmetry, -0.9, 0.9))
        iu_g, il_g = self._mouth.upper_inner, self._mouth.lower_inner
        fps = self.template.feature_points
        if vertices is None:
            sel = np.arange(len(neutral))
        else:
            mids = [fps[k] for k in ("2.2", "2.3") if k in fps]
            sel = np.unique(np.concatenate([np.asarray(vertices, dtype=np.int64), iu_g, il_g,
                                            np.asarray(mids, dtype=np.int64),
                                            self._roll.index]))
        act = {
            "lip_press": params[:, _P["lip_press"]],
            "protrude": params[:, _P["protrude"]],
            "round": params[:, _P["round"]],
            "spread_l": params[:, _P["spread"]] * (1 + a),
            "spread_r": params[:, _P["spread"]] * (1 - a),
            "lip_tuck": params[:, _P["lip_tuck"]],
            "upper_raise_l": params[:, _P["upper_raise"]] * (1 + a),
            "upper_raise_r": params[:, _P["upper_raise"]] * (1 - a),
        }
        names = [n for n in LIP_ACTIONS if n in self.fields]
        w = np.stack([act[n] for n in names], axis=1)                       # (T, k)
        f = np.stack([self.fields[n][sel] for n in names], axis=0) * scale  # (k, m, 3)
        skin = neutral[sel][None] + np.einsum("tk,knd->tnd", w, f)
        # rounding (o u w): the lips touch at the sides, leaving the central opening
        r = np.clip((params[:, _P["round"]] - 0.3) / 0.5, 0.0, 1.0)
        lateral = (r * r * (3.0 - 2.0 * r))[:, None] * self._lateral[None]      # (T, n)
        close = closure_amount(params[:, _P["lip_close"]])
        stretch = self._stretch_roll(skin, params, close, scale, sel)
        jaw = [np.asarray(self.template.jaw.transform(float(a))) for a in params[:, _P["jaw"]]]
        rolled = self._roll.displacement(params, scale, lateral=lateral[:, self._roll.index],
                                         stretch=stretch, neutral=neutral,
                                         rise=self._lip_rise(skin, neutral, sel, jaw))
        rolled = rolled[:, sel]     # added after the jaw: the contact lies level in the head
        lateral = lateral[:, sel]
        out = np.empty_like(skin)
        iu, il = np.searchsorted(sel, iu_g), np.searchsorted(sel, il_g)      # local indices
        xu, xl = neutral[iu_g, 0], neutral[il_g, 0]
        x_all = neutral[sel, 0]
        jaw_w = self._jaw_w[sel][:, None]
        rigid_u, rigid_l = self._close_rigid[0][sel], self._close_rigid[1][sel]
        roll_u, roll_l = self._roll.reach(params, scale, stretch)            # (T,), (T,) mm
        tuck = closure_amount(params[:, _P["lip_tuck"]]) * (1.0 - close)
        lat_max = lateral.max(axis=1) if lateral.size else np.zeros(len(params))
        tall_u, tall_l = self._roll.tallest(True) * scale, self._roll.tallest(False) * scale
        roll_u = np.maximum(roll_u, self._roll.contact_reach(lat_max, tall_u, True, scale))
        roll_l = np.maximum(roll_l, self._roll.contact_reach(lat_max, tall_l, False, scale))
        for k in range(skin.shape[0]):
            m = jaw[k]
            s = skin[k] + jaw_w * (skin[k] @ m[:3, :3].T + m[:3, 3] - skin[k]) + rolled[k]
            if close[k] > 0 or lat_max[k] > 0:
                amount = np.maximum(close[k], lateral[k])[:, None]               # (m, 1)
                # the red lip moves with the lip line as a whole (the skin around stretches),
                # and so does a strip rolled in beyond it
                w_u, w_l = rigid_u, rigid_l
                if roll_u[k] > 0 or roll_l[k] > 0:
                    w_u, w_l = _closure_weights_rolled(
                        self._close_geo, max(roll_u[k], self._rigid[0]),
                        max(roll_l[k], self._rigid[1]), sel)
                # gap vector (lower - upper inner contour) as a function of rest x
                lower_at_u = np.stack([np.interp(xu, xl, s[il, d]) for d in range(3)], axis=1)
                g_u = lower_at_u - s[iu]                                       # (nu, 3)
                if roll_u[k] > 0 or roll_l[k] > 0:
                    # rolled lips meet in height only: their rolled-in strips lie against
                    # each other, each lip as deep as it rolled (the lip line is not pulled
                    # forward or back by the other lip's roll)
                    rz = rolled[k, :, 2]
                    g_u[:, 2] -= np.interp(xu, xl, rz[il]) - rz[iu]
                g = np.stack([np.interp(x_all, xu, g_u[:, d]) for d in range(3)], axis=1)
                s = s + amount * (UPPER_SHARE * w_u[:, None]
                                  - (1 - UPPER_SHARE) * w_l[:, None]) * g
            if tuck[k] > 0:
                # f v: the lower lip rises until it touches the edge of the upper incisors
                # (``_tuck_drop`` below the upper lip line), whatever the jaw does
                target = np.interp(xl, xu, s[iu, 1]) + self._tuck_drop + TUCK_CONTACT_MM
                rise = np.clip(target - s[il, 1], 0.0, None)
                w_l = _closure_weights_rolled(self._close_geo, 0.0, roll_l[k], sel)[1]
                s = s.copy()
                s[:, 1] += tuck[k] * np.interp(x_all, xl, rise) * w_l
            out[k] = s
        if vertices is not None:
            return out[:, np.searchsorted(sel, np.asarray(vertices, dtype=np.int64))]
        return out


def lip_action_fields(template) -> dict[str, np.ndarray]:
    """Per-vertex displacement fields ``name -> (n, 3)`` mm of the lip actions on a template.

    Each field is 1 on the lips and falls off smoothly (Gaussian in the distance from the lips,
    s.d. 7 mm), so cheeks and chin follow a little and the rest of the head stays still:

    lip_press   lips pressed: 1.5 mm back, 1 mm thinner each;  protrude  6 mm forward (centre);
    round       corners 8 mm inwards, 1.5 mm forward, the middle 1.2 mm closer (each lip);
    spread_l/_r corners 5 mm outwards on that side, slightly back and up, the middle of the
                lips 0.6 mm apart (each lip; spread lips part over the teeth);
    lip_tuck    lower lip 3.5 mm up and 4.5 mm back (under the upper teeth, for f/v);
    upper_raise_l/_r  upper lip 4 mm up on that side.
    """
    v = np.asarray(template.vertices, dtype=float)
    mouth = MouthFrame.of(template)
    lips = _region(template, "lips")
    if lips.size == 0:
        lips = np.concatenate([mouth.upper_inner, mouth.lower_inner,
                               _region(template, "upper_lip"), _region(template, "lower_lip")])
    d, _ = cKDTree(v[lips]).query(v)
    w = np.exp(-0.5 * (d / 7.0) ** 2)
    w[lips] = 1.0
    inner_mouth = _region(template, "inner_mouth")
    if inner_mouth.size:
        w[inner_mouth] *= 0.5
    u = _side(template, mouth)                                   # +1 upper .. -1 lower
    hw = mouth.half_width
    dx = (v[:, 0] - mouth.centre[0]) / hw                        # -1 .. 1 across the mouth
    central = np.clip(1.0 - dx ** 2, 0.0, 1.0)
    side_l = 1.0 / (1.0 + np.exp(-(v[:, 0] - mouth.centre[0]) / 4.0))
    side_r = 1.0 - side_l
    up, low = 0.5 * (1 + u), 0.5 * (1 - u)
    z = np.zeros_like(w)
    f: dict[str, np.ndarray] = {}
    f["lip_press"] = np.stack([z, -1.0 * u * w, -1.5 * w], axis=1)
    f["protrude"] = np.stack([z, z, 6.0 * w * (0.6 + 0.4 * central)], axis=1)
    dxc = np.clip(dx, -1.2, 1.2)
    f["round"] = np.stack([-8.0 * dxc * w, -1.2 * u * central * w, 1.5 * w], axis=1)
    spread = np.stack([5.0 * dxc * w, 1.2 * dxc ** 2 * w + 0.6 * u * central * w,
                       -1.5 * dxc ** 2 * w], axis=1)
    f["spread_l"] = spread * side_l[:, None]
    f["spread_r"] = spread * side_r[:, None]
    tuck_w = w * low * np.exp(-0.5 * (dx / 0.8) ** 2)
    f["lip_tuck"] = np.stack([z, 3.5 * tuck_w, -4.5 * tuck_w], axis=1)
    raise_w = w * up * np.exp(-0.5 * (dx / 0.7) ** 2)
    raise_f = np.stack([z, 4.0 * raise_w, 0.5 * raise_w], axis=1)
    f["upper_raise_l"] = raise_f * side_l[:, None]
    f["upper_raise_r"] = raise_f * side_r[:, None]
    return f


ROLL_SHARE = (0.7, 0.84)   # stretch roll: share of the rest vermilion height (upper, lower lip)
                          # that rolls in over the teeth at full activation
CONTACT_ROLL = 0.4      # contact activation of lips that touch (the soft vermilion flattens)
PRESS_ROLL_GAIN = 1.0   # ... plus this per unit lip_press (/p/ 0.7 presses fully, /m/ 0.35 to 0.75)
CONTACT_SHARE = (0.6, 0.66)   # share of the local red-lip height (upper, lower lip) that the
                              # contact flattens at full activation (see LipRoll.displacement)
CONTACT_MAX_MM = 6.0    # ... and never more than this (template mm, scaled with the mouth)
CONTACT_DEPTH = 1.0     # mm the flattened strip reaches back into the contact per mm of it
                        # (1: it keeps its length)
RIGID_VERMILION = 1.0    # on closure the red lip moves with the lip line up to this share of
                         # its height (the closure's fall-off starts beyond it)
LIP_SLACK_MM = 4.0       # a gap the closing lips bridge with their slack, without rolling in
STRETCH_MM = 3.0         # stretch roll: excess ** 2 / STRETCH_MM mm of roll for a gap
                         # ``excess`` mm wider than the slack (shared by the lips like the gap)
STRETCH_BACK = 1.0       # ... and mm backwards per mm of that roll


def lip_roll_amounts(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,), (T,) roll-in activation 0..1 of the upper and lower lip for ``params`` (T, P).

    Pressing the closed lips together (p b m) flattens and rolls in the vermilion of both lips
    next to the lip line (ARKit's ``mouthPress`` with a little ``mouthRollUpper/Lower``); tucking the
    lower lip under the upper teeth (f v) rolls the lower lip in.
    """
    p = np.atleast_2d(np.asarray(params, dtype=float))
    # the lips roll in only once they touch, as hard as they are pushed together
    press = np.clip(CONTACT_ROLL + PRESS_ROLL_GAIN * p[:, _P["lip_press"]], 0.0, 1.0) \
        * contact_force(p[:, _P["lip_close"]])
    # a lower lip tucked under the teeth unrolls as the lips close onto each other (f -> b)
    tuck = np.clip(p[:, _P["lip_tuck"]], 0.0, 1.0) * (1.0 - closure_amount(p[:, _P["lip_close"]]))
    return press, np.clip(press + tuck, 0.0, 1.0)


@dataclass
class LipRoll:
    """Pressing and rolling the vermilion at the lip line (the built-in template's lips).

    For every front lip vertex: ``dist`` (n_l,) mm its rest distance from its lip's inner contour,
    ``height`` (n_l,) mm its lip's rest vermilion height at that x, ``direction`` (n_l, 3) the
    unit vector from the contour towards the outer lip contour (along the lip surface),
    ``upper`` (n_l,) bool. The lip's lining inside the mouth (``dist`` 0) moves with the lip line.

    Two movements (see :meth:`displacement`): lips that touch flatten against each other (the
    *contact*: the strip next to the line turns into the contact, facing the other lip), and
    lips pulled taut over a gap roll in over the teeth (the *stretch roll*).
    """

    index: np.ndarray
    dist: np.ndarray
    height: np.ndarray
    direction: np.ndarray
    upper: np.ndarray

    def measure(self, vertices: np.ndarray, scale: float = 1.0
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``dist``, ``height``, ``direction`` (see the class) and ``rise`` (n_l,) mm, the height
        of each vertex above (+) or below its lip line, measured on a person's neutral skin
        ``vertices`` (n, 3) mm instead of the template's: the same lip vertices and contours
        (persons' red lips differ in height, not only with the width of the mouth). Without
        outer lip contours: the template's values times ``scale``."""
        if self.contours is None or not len(self.index):
            return (self.dist * scale, self.height * scale, self.direction,
                    self.dist * scale * self.direction[:, 1])
        v = np.asarray(vertices, dtype=float)
        rise = np.zeros(len(self.index))
        dist = np.zeros(len(self.index))
        height = np.zeros(len(self.index))
        direction = np.zeros((len(self.index), 3))
        for upper, (inner, outer) in zip((True, False), self.contours):
            sel = np.nonzero(self.upper == upper)[0]
            if not sel.size:
                continue
            x = v[self.index[sel], 0]
            c_at, o_at = _contour_at(v, inner, x), _contour_at(v, outer, x)
            dv = o_at - c_at
            dv[:, 0] = 0.0
            height[sel] = np.linalg.norm(dv, axis=1)
            direction[sel] = dv / np.maximum(height[sel, None], 1e-6)
            rel = v[self.index[sel]] - c_at
            rel[:, 0] = 0.0
            dist[sel] = np.linalg.norm(rel, axis=1)
            rise[sel] = rel[:, 1]
        dist[self.lining] = 0.0
        rise[self.lining] = 0.0
        return dist, height, direction, rise

    def tallest(self, upper: bool) -> float:
        """The rest vermilion height (mm) of the upper or lower lip at its tallest point."""
        m = self.upper if upper else ~self.upper
        return float(self.height[m].max()) if m.any() else 0.0

    def contact_reach(self, act: np.ndarray, height: np.ndarray, upper, scale: float = 1.0
                      ) -> np.ndarray:
        """mm of red lip (from the lip line, along the lip) that the contact flattens for an
        activation ``act`` (clipped to 0..1) on a lip ``height`` mm tall there (broadcast):
        ``act * CONTACT_SHARE * height``, at most ``CONTACT_MAX_MM * scale`` (``scale``: the
        person's mouth width over the template's)."""
        share = np.where(upper, CONTACT_SHARE[0], CONTACT_SHARE[1])
        return np.minimum(np.clip(act, 0.0, 1.0) * share * height, CONTACT_MAX_MM * scale)

    def reach(self, params: np.ndarray, scale: float = 1.0,
              stretch: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(T,), (T,) mm: how far from the lip line the upper / lower lip is pressed into the
        contact or rolled in (at its tallest point); ``stretch`` (T, 2): the stretch-roll
        activations (see :meth:`displacement`)."""
        up, low = lip_roll_amounts(params)
        ru = self.contact_reach(up, self.tallest(True) * scale, True, scale)
        rl = self.contact_reach(low, self.tallest(False) * scale, False, scale)
        if stretch is not None:
            ru = np.maximum(ru, stretch[:, 0] * ROLL_SHARE[0] * self.tallest(True) * scale)
            rl = np.maximum(rl, stretch[:, 1] * ROLL_SHARE[1] * self.tallest(False) * scale)
        return ru, rl

    def _amount(self, act: np.ndarray, scale: float) -> np.ndarray:
        share = np.where(self.upper, ROLL_SHARE[0], ROLL_SHARE[1])
        reach = act * (share * self.height)[None] * scale
        return np.clip(reach - self.dist[None] * scale, 0.0, None)            # (T, n_l)

    def displacement(self, params: np.ndarray, scale: float = 1.0,
                     lateral: np.ndarray | None = None,
                     stretch: np.ndarray | None = None,
                     neutral: np.ndarray | None = None,
                     rise: np.ndarray | None = None) -> np.ndarray:
        """(T, n, 3) displacement; zeros except on the lip vertices. ``lateral`` (T, n_l): a
        further contact activation per lip vertex (the sides of rounded lips, which touch).
        ``neutral`` (n, 3): the person's neutral skin, on which the lips are measured
        (:meth:`measure`; default: the template's lips times ``scale``); ``rise`` (T, n_l) mm:
        each lip vertex's height above its lip line in the frame the displacement is added to
        (default: on ``neutral``), so the flattened strip comes to lie level with the line.

        *Contact* (lips that touch, :func:`lip_roll_amounts`; f/v: the lower lip against the
        upper teeth): soft lips pressed together flatten where they meet, so the contact zone
        spreads from the lip line onto the red lip. A reach of ``R`` mm
        (:meth:`contact_reach`) turns the strip within ``R`` of the line into the contact: a
        vertex ``d < R`` from the line comes to lie level with the line, ``CONTACT_DEPTH *
        (R - d)`` behind it (the strip folds into the contact and keeps its length; its painted
        side faces the other lip). The red lip beyond the strip follows towards the contact by
        ``R (h - d) / (h - R)`` along its height (the pressed tissue bulges into the contact),
        so the outer lip contour stays where it was and the red lip seen from the front keeps its height, as
        articulography of real closures shows (1-2 mm of squash, which the closure gives). No
        vertex moves more than about ``R * sqrt(1 + CONTACT_DEPTH ** 2)``.

        *Stretch roll* ``stretch`` (T, 2) upper / lower activations: lips pulled over a gap
        (closing over an open jaw) roll in over the teeth along the lip surface instead
        (``STRETCH_BACK`` back per mm), so they look thinner."""
        up, low = lip_roll_amounts(params)
        T = len(up)
        out = np.zeros((T, int(self.n), 3))
        if not len(self.index):
            return out
        act = np.where(self.upper[None], up[:, None], low[:, None])           # (T, n_l)
        if lateral is not None:
            act = np.maximum(act, lateral)
        if neutral is None:
            dist, height, direction = self.dist * scale, self.height * scale, self.direction
            rest_rise = dist * direction[:, 1]
        else:
            dist, height, direction, rest_rise = self.measure(neutral, scale)
        if rise is None:
            rise = rest_rise
        rise = np.where(self.lining[None] if self.lining is not None else False, 0.0,
                        np.broadcast_to(rise, act.shape))
        d, h = dist[None], height[None]
        r = np.minimum(self.contact_reach(act, h, self.upper[None], scale), 0.9 * h)  # (T, n_l)
        if stretch is not None:
            sa = np.where(self.upper[None], stretch[:, :1], stretch[:, 1:])
            sb = np.zeros((len(self.index), 3))
            sb[:, 2] = -STRETCH_BACK
            amount = self._amount(sa, scale)                                 # (T, n_l) mm
            out[:, self.index] = amount[..., None] * (self.direction + sb)[None]
            # the line rolled in further than the strip next to it: level with it, not above
            line_amount = (sa * np.where(self.upper, ROLL_SHARE[0], ROLL_SHARE[1])[None]
                           * self.height[None] * scale)
            rise = rise + (amount - line_amount) * self.direction[None, :, 1]
        band = d < r
        # level with the line: along the lip's height only (the strip does not slide forward
        # or back with the slope of the lip), then back into the contact
        follow = r * np.clip((h - d) / np.maximum(h - r, 1e-6), 0.0, 1.0) * direction[None, :, 1]
        out[:, self.index, 1] -= np.where(band, rise, follow)
        out[:, self.index, 2] -= CONTACT_DEPTH * np.clip(r - d, 0.0, None)
        return out

    n: int = 0
    lining: np.ndarray | None = None       # (n_l,) bool: the vertex lines the inside of the lip
    contours: tuple | None = None          # ((inner, outer) vertex indices) of the upper, lower lip


def _contour_at(v: np.ndarray, contour: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(m, 3) points of the polyline ``v[contour]`` (sorted by x here) interpolated at ``x``."""
    c = v[contour]
    c = c[np.argsort(c[:, 0], kind="stable")]
    return np.stack([np.interp(x, c[:, 0], c[:, d]) for d in range(3)], axis=1)


def lip_roll_geometry(template, mouth: MouthFrame) -> LipRoll:
    """The :class:`LipRoll` of a template with the regions ``upper_lip`` / ``lower_lip`` (or
    ``lips``), the inner contours of ``mouth`` and, if present, ``outer_lip_upper/lower``."""
    v = np.asarray(template.vertices, dtype=float)
    n = len(v)
    inner_mouth = set(_region(template, "inner_mouth").tolist())
    idx_all, dist_all, h_all, dir_all, up_all, lin_all, contours = [], [], [], [], [], [], []
    side = _side(template, mouth)
    for upper, contour, outer_name, lip_name in (
            (True, mouth.upper_inner, "outer_lip_upper", "upper_lip"),
            (False, mouth.lower_inner, "outer_lip_lower", "lower_lip")):
        lip = _region(template, lip_name)
        if not lip.size:
            lip = _region(template, "lips")
            lip = lip[(side[lip] > 0) == upper]
        lining = np.array(sorted(set(lip.tolist()) & inner_mouth), dtype=np.int64)
        lining = lining[(side[lining] >= 0) == upper] if lining.size else lining
        lip = np.array(sorted(set(lip.tolist()) - inner_mouth), dtype=np.int64)
        outer = _region(template, outer_name)
        if lip.size == 0 or contour.size < 2:
            continue
        c = v[contour[np.argsort(v[contour, 0], kind="stable")]]
        if outer.size >= 2:
            o = v[outer[np.argsort(v[outer, 0], kind="stable")]]
        else:                          # no outer contour: the lip vertex farthest from the line
            far = lip[np.argmax(np.abs(v[lip, 1] - c[:, 1].mean()))]
            o = np.array([[c[0, 0], v[far, 1], v[far, 2]], [c[-1, 0], v[far, 1], v[far, 2]]])
        x = v[lip, 0]
        c_at = np.stack([np.interp(x, c[:, 0], c[:, d]) for d in range(3)], axis=1)
        o_at = np.stack([np.interp(x, o[:, 0], o[:, d]) for d in range(3)], axis=1)
        d = o_at - c_at
        d[:, 0] = 0.0
        height = np.linalg.norm(d, axis=1)
        direction = d / np.maximum(height[:, None], 1e-6)
        rel = v[lip] - c_at
        rel[:, 0] = 0.0
        dist = np.linalg.norm(rel, axis=1)
        # the front of the lip, between the lip line and the outer contour ...
        front = (rel * direction).sum(1) >= -0.05
        # ... and its lining inside the mouth, which goes back with the lip line (dist 0)
        near = np.zeros(len(lining), dtype=bool)
        if lining.size:
            lx = v[lining, 0]
            l_at = np.stack([np.interp(lx, c[:, 0], c[:, d]) for d in range(3)], axis=1)
            near = np.linalg.norm((v[lining] - l_at)[:, 1:], axis=1) < 8.0
        ln = lining[near]
        l_dir = direction[np.argmin(np.abs(x[None] - v[ln, 0][:, None]), axis=1)] if ln.size \
            else np.zeros((0, 3))
        l_h = height[np.argmin(np.abs(x[None] - v[ln, 0][:, None]), axis=1)] if ln.size \
            else np.zeros(0)
        idx_all.append(np.concatenate([lip[front], ln]))
        dist_all.append(np.concatenate([dist[front], np.zeros(len(ln))]))
        h_all.append(np.concatenate([height[front], l_h]))
        dir_all.append(np.concatenate([direction[front], l_dir]))
        up_all.append(np.full(int(front.sum()) + len(ln), upper))
        lin_all.append(np.r_[np.zeros(int(front.sum()), bool), np.ones(len(ln), bool)])
        contours.append((contour, outer) if outer.size >= 2 else None)
    if not idx_all:
        return LipRoll(np.zeros(0, np.int64), np.zeros(0), np.zeros(0), np.zeros((0, 3)),
                       np.zeros(0, bool), n)
    both = len(contours) == 2 and all(c is not None for c in contours)
    return LipRoll(np.concatenate(idx_all), np.concatenate(dist_all), np.concatenate(h_all),
                   np.concatenate(dir_all), np.concatenate(up_all), n,
                   lining=np.concatenate(lin_all), contours=tuple(contours) if both else None)


def _side(template, mouth: MouthFrame) -> np.ndarray:
    """(n,) +1 on the upper lip and above the mouth line, -1 on the lower lip and below, smooth."""
    v = np.asarray(template.vertices, dtype=float)
    u = np.tanh((v[:, 1] - mouth.centre[1]) / 3.0)
    for name, sign in (("upper_lip", 1.0), ("inner_lip_upper", 1.0),
                       ("lower_lip", -1.0), ("inner_lip_lower", -1.0)):
        idx = _region(template, name)
        if idx.size:
            u[idx] = sign
    return u


LATERAL_CONTACT = (0.25, 0.6)   # rounded lips touch from this share of the mouth half-width
                                # outwards (fully from the second value on)
TUCK_CONTACT_MM = 0.5   # f v: the lower lip line ends this far above the upper incisal edge


def _incisal_drop(template, mouth: MouthFrame) -> float:
    """How far (mm, < 0) the edge of the upper incisors lies below the upper lip line at the
    middle of the mouth, on the rest template (its ``upper_teeth`` part; -3 mm without one)."""
    parts = getattr(template, "parts", {}) or {}
    teeth = parts.get("upper_teeth")
    if teeth is None:
        return -3.0
    tv = np.asarray(getattr(teeth, "vertices", teeth), dtype=float)
    front = tv[np.abs(tv[:, 0] - mouth.centre[0]) < 0.25 * mouth.half_width]
    if not len(front):
        return -3.0
    v = np.asarray(template.vertices, dtype=float)
    iu = mouth.upper_inner
    line = float(v[iu[np.argmin(np.abs(v[iu, 0] - mouth.centre[0]))], 1])
    return float(np.clip(front[:, 1].min() - line, -8.0, -1.0))


def _closure_weights_rolled(geo, roll_u: float, roll_l: float,
                            sel: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Closure weights when the lips are rolled in by ``roll_u`` / ``roll_l`` mm: the fall-off
    starts that far from the lip line (see :func:`_closure_weights`); for the vertices ``sel``
    (sorted indices) only, when given."""
    du, dl, u, cu, cl = geo
    if sel is not None:
        du, dl, u = du[sel], dl[sel], u[sel]
        cu = np.searchsorted(sel, cu)
        cl = np.searchsorted(sel, cl)
    wu = np.exp(-0.5 * (np.clip(du - roll_u, 0.0, None) / 7.0) ** 2) * 0.5 * (1 + u)
    wl = np.exp(-0.5 * (np.clip(dl - roll_l, 0.0, None) / 9.0) ** 2) * 0.5 * (1 - u)
    wu[cu], wl[cu] = 1.0, 0.0
    wu[cl], wl[cl] = 0.0, 1.0
    return wu, wl


def _closure_weights(template, mouth: MouthFrame, parts: bool = False):
    """(n,), (n,) how much each vertex follows the upper / lower inner lip contour on closure
    (exactly 1 on the contour, Gaussian fall-off: s.d. 7 mm above, 9 mm below). With ``parts``:
    the distances and sides they are made of, for :func:`_closure_weights_rolled`."""
    v = np.asarray(template.vertices, dtype=float)
    u = _side(template, mouth)
    du, _ = cKDTree(v[mouth.upper_inner]).query(v)
    dl, _ = cKDTree(v[mouth.lower_inner]).query(v)
    if parts:
        return du, dl, u, mouth.upper_inner, mouth.lower_inner
    wu = np.exp(-0.5 * (du / 7.0) ** 2) * 0.5 * (1 + u)
    wl = np.exp(-0.5 * (dl / 9.0) ** 2) * 0.5 * (1 - u)
    wu[mouth.upper_inner], wl[mouth.upper_inner] = 1.0, 0.0
    wu[mouth.lower_inner], wl[mouth.lower_inner] = 0.0, 1.0
    return wu, wl


# ------------------------------------------------------------------------------------- tongue
def posed_tongue(tongue: np.ndarray, tip: float, back: float) -> np.ndarray:
    """Tongue part vertices ``(m, 3)`` with the tip raised by ``tip`` (0..1, up to 8 mm, the
    front third) and the back raised by ``back`` (0..1, up to 6 mm, the rear half); the tongue
    is given in the rest pose (apply the jaw afterwards)."""
    t = np.asarray(tongue, dtype=float)
    z = t[:, 2]
    span = max(float(z.max() - z.min()), 1e-6)
    s = (z - z.min()) / span                                        # 0 back .. 1 tip
    tip_w = np.clip((s - 0.6) / 0.4, 0.0, 1.0) ** 1.5
    back_w = np.exp(-0.5 * ((s - 0.3) / 0.18) ** 2)
    out = t.copy()
    out[:, 1] += 8.0 * float(tip) * tip_w + 6.0 * float(back) * back_w
    return out
