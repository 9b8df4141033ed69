"""The trained networks a blend needs, from their checkpoints, as the kernel's arrays (``MBNNArrays``).

Shared by ``scripts/export.py`` and ``scripts/simulate.py compensator=mbnn``: the same checks (file,
region, sample time) and the same one weight layout as ``scripts/compensate.py``. The checkpoints are read
safely and validated by ``learning.checkpoint.load_checkpoint`` (nothing in a file is run).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError, require
from ..learning.checkpoint import load_checkpoint, model_from_checkpoint
from ..deploy import BLENDS, SLOT_NAMES, single_arrays
from ..learning.mbnn import LuGreMBNN, pair_arrays
from ..physics.loop import MBNNArrays


@dataclass
class Network:
    model: LuGreMBNN
    path: str
    sha256: str
    epoch: int | None


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def require_checkpoints(blend: str, start: str, reverse: str) -> None:
    """ConfigError naming the checkpoint field a blend needs and did not get."""
    require(blend in BLENDS, "blend", f"one of {', '.join(BLENDS)}", blend)
    for slot in BLENDS[blend][1]:
        name = SLOT_NAMES[slot]
        if not (start, reverse)[slot]:
            raise ConfigError(f"{name}_checkpoint: blend={blend} needs a region={name} checkpoint.pt (got none)")


def load_networks(blend: str, start: str, reverse: str, dt: float) -> dict[int, Network]:
    """The networks of ``blend`` by kernel slot (0 motion start, 1 reversal), each checked for its region and dt."""
    require_checkpoints(blend, start, reverse)
    out = {}
    for slot in BLENDS[blend][1]:
        name, path = SLOT_NAMES[slot], (start, reverse)[slot]
        field = f"{name}_checkpoint"
        ck = load_checkpoint(Path(path), field)
        if ck.get("region") != name:
            raise ConfigError(f"{field}: {path!r} was trained on region '{ck.get('region')}', expected '{name}'")
        if abs(ck["dt"] - dt) > 1e-15 * dt:  # ck validated by load_checkpoint: a finite dt > 0 s
            raise ConfigError(f"{field}: {path!r} was trained at dt = {ck['dt']} s, must equal plant.dt = {dt} s")
        out[slot] = Network(model_from_checkpoint(ck, field), str(Path(path).resolve()), sha256(Path(path)),
                            ck.get("epoch"))
    return out


def network_arrays(networks: dict[int, Network]) -> MBNNArrays:
    """Both slots as ``pair_arrays`` stacks them; a lone network in its slot with zeros in the other."""
    if len(networks) == 2:
        return pair_arrays(networks[0].model, networks[1].model)
    (slot, net), = networks.items()
    return single_arrays(net.model.export(), slot)
