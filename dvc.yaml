# The default pipeline: `dvc repro` runs every stage; each reads params.yaml (its own section
# by key, plus the common keys it depends on) and writes one artifact.
stages:
  gen_worlds:
    cmd: e2eplan gen-worlds --out worlds.h5 --png worlds.png --workers 2
    deps:
      - e2eplan/world
      - e2eplan/geometry/world.py
      - e2eplan/artifacts.py
    params:
      - gen_worlds
    outs:
      - worlds.h5
    plots:
      - worlds.png:
          cache: false
