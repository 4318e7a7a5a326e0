"""Typed configuration: one dataclass section per stage, loaded from presets, params files and --set.

Precedence (DESIGN §12): built-in defaults < preset (``--preset NAME``, a params file shipped in
``pipelines/``) < params file (``--params FILE``; with neither option, ``params.yaml`` in the
working directory if present) < ``--set section.key=value`` (repeatable; nested sections use
dots, e.g. ``common.limits.v_max=5``).

Unknown keys, wrong types and out-of-range values are refused with a one-line
:class:`~e2eplan.errors.ConfigError` that names the key.

Each field carries one attribute docstring (the string literal right after it); ranges are given
with :func:`param` (``ge``, ``gt``, ``le``, ``lt``, ``choices``). ``e2eplan params`` prints every
key with its value and its docstring.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from e2eplan.configlib import (_nest, build, deep_merge, describe, field_docs, getattr_default,  # noqa: F401  (re-exported)
                               parse_set, read_yaml, stage_config, to_dict)
from e2eplan.errors import ConfigError

PRESETS_DIR = Path(__file__).resolve().parent / "presets"
"""Where the named presets (``tiny``, ``default``, ``paper``) live: ``e2eplan/presets``, in the
source tree a link to ``pipelines/`` (the one copy, edited there), in a wheel the files themselves."""
if not PRESETS_DIR.is_dir():  # a checkout whose file system dropped the link
    PRESETS_DIR = Path(__file__).resolve().parent.parent / "pipelines"


# --------------------------------------------------------------------------- the sections

from e2eplan.common import CommonConfig  # noqa: E402,F401  (re-exported)
from e2eplan.expert.config import RecordExpertsConfig  # noqa: E402
from e2eplan.primitives.config import BuildPrimitivesConfig  # noqa: E402
from e2eplan.render.config import RenderDatasetConfig  # noqa: E402
from e2eplan.world.config import GenWorldsConfig  # noqa: E402
from e2eplan.train.config import TrainConfig  # noqa: E402
from e2eplan.sim.config import SimConfig  # noqa: E402
from e2eplan.bench.config import BenchConfig  # noqa: E402
from e2eplan.aggregate.config import AggregateConfig  # noqa: E402


def _section(cls: type) -> Any:
    """A field of :class:`Params` that holds the default ``cls`` section."""
    return field(default_factory=cls)


@dataclass
class Params:
    """All sections of params.yaml."""

    common: CommonConfig = _section(CommonConfig)
    """Settings several stages share."""
    gen_worlds: GenWorldsConfig = _section(GenWorldsConfig)
    """gen-worlds: random worlds of columns and rings."""
    record_experts: RecordExpertsConfig = _section(RecordExpertsConfig)
    """record-experts: the classical corridor planner run receding-horizon."""
    build_primitives: BuildPrimitivesConfig = _section(BuildPrimitivesConfig)
    """build-primitives: the k-means motion-primitive library."""
    render_dataset: RenderDatasetConfig = _section(RenderDatasetConfig)
    """render-dataset: depth images and labels."""
    train: TrainConfig = _section(TrainConfig)
    """train: the planner network, imitation and joint modes."""
    sim: SimConfig = _section(SimConfig)
    """fly (and the benchmark's closed loop): quadrotor, controller, camera, rates, classical map."""
    bench: BenchConfig = _section(BenchConfig)
    """bench: the ablation on the test split and the closed-loop benchmark on the test worlds."""
    aggregate: AggregateConfig = _section(AggregateConfig)
    """aggregate: DAgger rounds, the learned model flown on the train worlds, labelled by the expert."""


def preset_names() -> list[str]:
    """Names of the shipped presets."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.yaml"))


def load_params(
    preset: str | None = None,
    params_file: str | Path | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    cwd: Path | None = None,
) -> Params:
    """Resolve the configuration: defaults < preset < params file < overrides."""
    data: dict[str, Any] = {}
    if preset is not None:
        path = PRESETS_DIR / f"{preset}.yaml"
        if not path.exists():
            raise ConfigError(f"unknown preset '{preset}' (available: {', '.join(preset_names())})")
        data = deep_merge(data, read_yaml(path))
    if params_file is not None:
        data = deep_merge(data, read_yaml(Path(params_file)))
    elif preset is None:
        local = (cwd or Path.cwd()) / "params.yaml"
        if local.exists():
            data = deep_merge(data, read_yaml(local))
    for item in overrides:
        parts, value = parse_set(item)
        node = data
        for part in parts[:-1]:
            nxt = node.get(part)
            if not isinstance(nxt, dict):
                nxt = {}
                node[part] = nxt
            node = nxt
        node[parts[-1]] = value
    return build(Params, _nest(data))
