"""Contact pairs and parameters: the seed's Eq. (1) for self-contact (Table 5) and the same law,
with parameters of our own, for contact with the environment.

Eq. (1) of Pascoletti et al. (2019)::

    F_n = K g^e + STEP(g, 0, d_max, C_max) dg/dt

g = penetration, dg/dt its rate; STEP is the cubic step of MSC ADAMS (the seed's software):
STEP(x, x0, h0, x1, h1) = h0 + (h1 - h0) D^2 (3 - 2 D), D = (x - x0)/(x1 - x0) clipped to [0, 1].

How it is applied (docs/decisions.md, C1-C4): fallsweep computes every contact itself in JAX
(fallsweep.physics.contact) and applies Eq. (1) exactly as a penalty force at the contact point;
MuJoCo's own contact solver is switched off.  The normal force's stiffness and damping are
integrated linearly implicitly by the engine (fallsweep.physics.dynamics), so Eq. (1) runs at
the seed's C_max; two limits remain, both documented: the explicit friction's viscous
coefficient is at most ``DAMPING_CAP * m / 0.5 ms`` (m = segment or reduced pair mass; a
constant of the law, fallsweep.physics.scheme.FRICTION_DT_S, decision T4), with an anchor
spring beside it on the environment contacts (STICK_XI_M, decision C9: static friction), and
the normal force never pulls (F_n >= 0).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

#: seed Table 5 self-contact pairs (I geometry, J geometry), in the seed's order.
SELF_CONTACT_PAIRS: tuple[tuple[str, str], ...] = (
    ("r_upper_leg", "l_upper_leg"),
    ("r_lower_leg", "l_lower_leg"),
    ("r_upper_arm", "l_upper_arm"),
    ("r_lower_arm", "l_lower_arm"),
    ("r_upper_arm", "l_lower_arm"),
    ("r_lower_arm", "l_upper_arm"),
    ("l_upper_arm", "head"),
    ("r_upper_arm", "head"),
    ("l_lower_arm", "head"),
    ("r_lower_arm", "head"),
    ("l_upper_arm", "upper_torso"),
    ("r_upper_arm", "upper_torso"),
    ("l_upper_arm", "central_torso"),
    ("r_upper_arm", "central_torso"),
)


class ContactLaw(NamedTuple):
    """Parameters of Eq. (1); every field is a scalar (or a per-segment array) so it can be
    swept.  With a soft-tissue layer (decision C8) the elastic term is
    ``K_tissue g^e + K max(g - t_tissue, 0)^e``: the tissue alone until the layer is compressed,
    then the rigid law on top (bone on the floor).  K_tissue = t_tissue = 0 is Eq. (1) itself."""

    K: float        #: N/m^e
    e: float        #: exponent of the elastic term
    C_max: float    #: N s/m
    d_max: float    #: m, penetration at which the full damping C_max is reached
    mu: float       #: Coulomb friction coefficient (0 = frictionless)
    K_tissue: float = 0.0   #: N/m^e, the soft-tissue layer's stiffness (0: none)
    t_tissue: float = 0.0   #: m, the layer's compressible depth before the rigid K acts


#: seed Table 5: K = 1e3 N/m^e, e = 1.1, C_max = 1e4 N s/m, d_max = 1e-4 m.  The seed gives no
#: friction for self-contact; 0.3 is a skin-on-skin/clothing value (decision C3).
SELF_CONTACT = ContactLaw(K=1.0e3, e=1.1, C_max=1.0e4, d_max=1.0e-4, mu=0.3)

#: Body-environment contact (the seed gives none; decision C2).  Hertz exponent e = 1.5 (sphere
#: on a flat, the head/skin on a rigid floor); K = 8e7 N/m^1.5 chosen so that the head drop of 49 CFR 572.32
#: (376 mm onto a rigid plate, 225-275 g) gives 240 g (dt 0.1 ms; 235 g at 0.5 ms, 238 g at 10 us), tested;
#: C_max ramped in over 1 mm (ADAMS IMPACT practice) gives a restitution of about 0.4-0.5;
#: mu = 0.5, dry friction of clothed skin on concrete/floor boards.
ENVIRONMENT_CONTACT = ContactLaw(K=8.0e7, e=1.5, C_max=2.0e3, d_max=1.0e-3, mu=0.5)

#: Soft tissue of the trunk and thighs against the environment (decision C8; issue 16).  The
#: head keeps the head-drop law above, fitted to a dummy head on steel; applied to the pelvis
#: it gave 22-53 kN hip peaks where human sideways falls give about 3-4 kN.
#:
#: * K_tissue = 1.5e5 N/m^1.5: the Hertz equivalent of the hip-impact data, 1.0-1.4e5 from the
#:   consensus values of Robinovitch et al. 2009 (Osteoporos Int 20:1977: effective pelvic
#:   stiffness 39-55 kN/m, effective mass 22-33 kg, 3.4 m/s) and 1.3-2.1e5 from the pelvis
#:   release tests of Choi, Park & Choi 2023 (J Biomech 162:111885: 848-998 N at a secant
#:   stiffness of 24.6-35.6 kN/m); the lower thorax of Haffner et al. 1996 (AAAM 40: 2.29 kN at
#:   59 mm, 23.5 kg at 4.3 m/s) gives 1.6e5.  Our arithmetic, docs/issue16_sources.md.
#: * t_tissue = 0.10 m: the consensus impact (27.5 kg at 3.4 m/s, 159 J) compresses this layer
#:   9.3 cm at 4.3 kN without damping (F = v sqrt(k m) = 4.0 kN, deflection F / k = 8.5 cm in the
#:   consensus model itself), so such a fall stays in the tissue and a harder one (the 1-1.5 kJ
#:   of a fall from height) reaches the rigid law beyond it, as bone meets the floor.
#: * C_max = 1.1e3 N s/m over d_max = 1 cm: van Toen et al. 2012 (Spine 37:E519) give the
#:   buttocks k = 180 kN/m, c = 3.1 kN s/m, a damping ratio of about 0.5 with 54 kg; the same
#:   ratio on the consensus stiffness and mass is c = 2 (0.5) sqrt(47e3 x 27.5) = 1.1e3 N s/m.
#:   Ramped in over 1 cm (a tenth of the layer; an assumption, the sources give a linear
#:   damper): the 1-DoF consensus impact then peaks at 3.4 kN with a restitution of 0.30.
#: * K = 8e7, e = 1.5, mu = 0.5: the rigid law above, for bone under the compressed layer.
SOFT_TISSUE_CONTACT = ContactLaw(K=8.0e7, e=1.5, C_max=1.1e3, d_max=1.0e-2, mu=0.5,
                                 K_tissue=1.5e5, t_tissue=0.10)

#: Arms, lower legs and neck: the same tissue, a layer of 3 cm (an assumption: no impact data
#: for these segments was found; their soft tissue is a few centimetres deep, thinner than the
#: 8-10 cm effective deflection of the hip; decision C8).
LIMB_TISSUE_CONTACT = SOFT_TISSUE_CONTACT._replace(t_tissue=0.03)

#: The environment law of each segment (decision C8): the head keeps the law the head drop
#: certifies, the feet the same rigid law (a shod foot; standing on a 1.5e5 law would sink
#: 1.8 cm), the trunk and thighs the hip/thorax tissue, the other segments the limb tissue.
SEGMENT_ENVIRONMENT_LAW: dict[str, ContactLaw] = {
    "head": ENVIRONMENT_CONTACT, "r_foot": ENVIRONMENT_CONTACT, "l_foot": ENVIRONMENT_CONTACT,
    "lower_torso": SOFT_TISSUE_CONTACT, "central_torso": SOFT_TISSUE_CONTACT,
    "upper_torso": SOFT_TISSUE_CONTACT,
    "r_upper_leg": SOFT_TISSUE_CONTACT, "l_upper_leg": SOFT_TISSUE_CONTACT,
    "neck": LIMB_TISSUE_CONTACT,
    "r_upper_arm": LIMB_TISSUE_CONTACT, "l_upper_arm": LIMB_TISSUE_CONTACT,
    "r_lower_arm": LIMB_TISSUE_CONTACT, "l_lower_arm": LIMB_TISSUE_CONTACT,
    "r_lower_leg": LIMB_TISSUE_CONTACT, "l_lower_leg": LIMB_TISSUE_CONTACT,
}


def environment_laws(segments: tuple[str, ...]) -> ContactLaw:
    """The environment law of every segment, as a ContactLaw of (G,) float arrays in the order
    of ``segments`` (the engine's geom order)."""
    try:
        laws = [SEGMENT_ENVIRONMENT_LAW[s] for s in segments]
    except KeyError as e:
        raise ValueError(f"no environment contact law for segment {e.args[0]!r}; allowed: "
                         f"{', '.join(SEGMENT_ENVIRONMENT_LAW)}") from None
    return ContactLaw(*[np.array([float(getattr(law, f)) for law in laws])
                        for f in ContactLaw._fields])

#: Fraction of the critical one-step damping m/dt allowed for the (explicit) friction term, dt
#: the fixed reference step FRICTION_DT_S = 0.5 ms (decisions C4, T4).
DAMPING_CAP = 0.5

#: Pre-sliding distance of the friction anchor (m; decision C9): an environment contact point
#: is held by a tangential spring of stiffness mu F_n / STICK_XI_M to the point where it
#: stuck (the spring-slider of Cundall & Strack 1979, Geotechnique 29:47-65; the "bristle" of
#: Haessig & Friedland 1991, J Dyn Sys Meas Control 113:354-362); the spring's force reaches
#: the Coulomb limit mu F_n after STICK_XI_M of slip, and the anchor then slides with the
#: contact.  1 mm: a regularisation, small beside the 2 cm rest ball (reductions.REST_DISPLACEMENT_M)
#: and the 0.15 m a scene survey knows a landmark to; the sensitivity is in bench/RESULTS.md.
STICK_XI_M = 1.0e-3


def pair_indices(segments: tuple[str, ...]) -> np.ndarray:
    """(14, 2) segment indices of the Table 5 pairs."""
    idx = {s: i for i, s in enumerate(segments)}
    return np.array([[idx[a], idx[b]] for a, b in SELF_CONTACT_PAIRS], dtype=np.int32)
