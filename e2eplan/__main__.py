"""``python -m e2eplan`` (and ``torchrun -m e2eplan``): the command line."""

from e2eplan.entry import main

if __name__ == "__main__":
    main()
