"""``python -m replication <command>``: the command line (:mod:`replication.cli`)."""

from replication.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
