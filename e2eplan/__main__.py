"""``python -m e2eplan`` (and ``torchrun -m e2eplan``): the command line."""

from e2eplan.cli import run

if __name__ == "__main__":
    run()
