"""``python -m fourier_sac``: the ``fourier-sac`` command line."""

from .cli import main

if __name__ == "__main__":
    raise SystemExit(main())
