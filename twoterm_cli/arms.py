"""Arm configurations: one full filter/workcell/policy setting, hashed for storage.

An arm's identity is everything that changes its episodes: the resolved
workcell content (not the path it was read from), the policy and its
checkpoint digest, the step cap, the forecast horizon and gain, every
predicate and fallback parameter, the sensing noise, the stepping backend and
the simulation version. Two arms with the same identity give the same episode
at the same seed, so resume reuses stored episodes only across equal
identities. Paths are labels: the same workcell file named by a relative or
an absolute path is one arm, and an edited file is a new one.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, fields

from .control import SIM_VERSION

try:  # CPython's own SHA-256 (_sha2 from 3.12, _sha256 before): the digest hashlib.sha256 gives, without
    from _sha2 import sha256 as _sha256  # loading OpenSSL's libcrypto, 10 to 20 ms of `workcells show`
except ImportError:
    try:
        from _sha256 import sha256 as _sha256
    except ImportError:  # an interpreter without them
        from hashlib import sha256 as _sha256


def canonical_json(data) -> str:
    """Return canonical JSON (sorted keys, no spaces) of plain data."""
    return json.dumps(data, sort_keys=True, separators=(",", ":"))


def digest(data, length: int = 64) -> str:
    """Return the SHA-256 hex digest (first ``length`` characters) of plain data's canonical JSON."""
    return _sha256(canonical_json(data).encode()).hexdigest()[:length]


@dataclass(frozen=True)
class ArmConfig:
    """One arm of an experiment. Margins in metres; ``predicate='none'`` is the unfiltered arm."""

    workcell: str  # the workcell's name (from its file)
    policy: str  # as given: scripted, scripted_arc, openvla:PATH, bc:PATH
    predicate: str = "none"
    margin_m: float | None = None
    floor_m: float | None = None
    fallback: str | None = None
    horizon: int = 3
    noise_kind: str = "none"  # none | terminal | payload
    noise_sigma_m: float = 0.0
    extra: dict = field(default_factory=dict)  # policy options, occupancy predicates
    fallback_params: dict = field(default_factory=dict)  # the fallback's resolved parameters, defaults included
    workcell_spec: dict = field(default_factory=dict)  # resolved workcell content, SI units (WorkcellSpec.to_data)
    policy_digest: str = ""  # checkpoint content hash; '' for scripted policies
    max_steps: int | None = None  # effective cap on control steps per episode
    backend: str = "robosuite"  # the stepping path
    forecast_gain: list | None = None  # (2, 3) metres per unit command per step, filtered arms only
    sim_version: str = SIM_VERSION

    def to_json(self) -> str:
        """Return canonical JSON (sorted keys, no spaces) of this arm."""
        return canonical_json(asdict(self))

    def identity(self) -> dict:
        """Return the plain data the arm's hash covers: everything but labels.

        A policy with a checkpoint digest is known by its kind and digest, so
        the checkpoint's path is only a label.
        """
        data = asdict(self)
        if self.policy_digest:
            data["policy"] = self.policy.split(":", 1)[0]
        return data

    @property
    def config_hash(self) -> str:
        """Return the stable SHA-256 of the identity's canonical JSON, hex."""
        return digest(self.identity())

    def trunk_key(self) -> tuple:
        """Return what decides this arm's unfiltered episode: arms with equal keys share a trunk.

        Everything but the filter (predicate, margins, fallback, horizon,
        forecast gain, sensing noise) and offline occupancy.
        """
        policy_opts = tuple(sorted((k, v) for k, v in self.extra.items() if k != "occupancy"))
        return (self.workcell_digest or self.workcell, canonical_json(self.workcell_spec), self.policy_digest or self.policy,
                self.max_steps, self.backend, self.sim_version, policy_opts)

    @property
    def workcell_digest(self) -> str:
        """Return the digest of the resolved workcell content ('' when unknown, as in old databases)."""
        return digest(self.workcell_spec, 16) if self.workcell_spec else ""

    @classmethod
    def from_json(cls, text: str) -> "ArmConfig":
        """Return the arm stored as ``text`` (older rows lack newer fields: their defaults apply)."""
        data = json.loads(text)
        known = {f.name for f in fields(cls)}
        cfg = cls(**{k: v for k, v in data.items() if k in known})
        if "sim_version" not in data:
            object.__setattr__(cfg, "sim_version", "1")  # written before versions were recorded
        return cfg

    @property
    def filtered(self) -> bool:
        """Return whether this arm runs a filter."""
        return self.predicate != "none"

    def label(self) -> str:
        """Return a short human label, margins in mm."""
        if not self.filtered:
            return "No filter"
        parts = [self.predicate]
        if self.margin_m is not None:
            parts.append(f"{self.margin_m * 1000:g} mm")
        if self.floor_m is not None:
            parts.append(f"floor {self.floor_m * 1000:g} mm")
        if self.fallback:
            parts.append(self.fallback)
        if self.noise_kind != "none":
            parts.append(f"{self.noise_kind} {self.noise_sigma_m * 1000:g} mm")
        return ", ".join(parts)
