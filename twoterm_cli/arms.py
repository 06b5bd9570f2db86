"""Arm configurations: one full filter/workcell/policy setting, hashed for storage."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class ArmConfig:
    """One arm of an experiment. Margins in metres; ``predicate='none'`` is the unfiltered arm."""

    workcell: str
    policy: str
    predicate: str = "none"
    margin_m: float | None = None
    floor_m: float | None = None
    fallback: str | None = None
    horizon: int = 3
    noise_kind: str = "none"  # none | terminal | payload
    noise_sigma_m: float = 0.0
    extra: dict = field(default_factory=dict)  # fallback parameters, workcell file digest, ...

    def to_json(self) -> str:
        """Return canonical JSON (sorted keys, no spaces) of this arm."""
        return json.dumps(asdict(self), sort_keys=True, separators=(",", ":"))

    @property
    def config_hash(self) -> str:
        """Return the stable SHA-256 of the canonical JSON, hex."""
        return hashlib.sha256(self.to_json().encode()).hexdigest()

    @classmethod
    def from_json(cls, text: str) -> "ArmConfig":
        """Return the arm stored as ``text``."""
        return cls(**json.loads(text))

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
