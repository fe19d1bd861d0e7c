"""``python -m avhead`` is the ``avhead`` command."""

if __name__ == "__main__":
    from avhead.cli import main

    raise SystemExit(main())
