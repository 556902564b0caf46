"""``python -m mavp`` runs the ``mavp`` command."""

from mavp.cli.main import main

if __name__ == "__main__":
    main()
