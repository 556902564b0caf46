"""The checksum commands: ``mavp policy verify RUN``, ``mavp map verify MAP`` and
``mavp dataset verify DATA``. Each checks every file of its artefact against the sha256
recorded when it was written and prints one line per checkpoint / episode; a mismatch is
``mavp: error: ...`` naming the file (exit 2). ``--stamp`` records checksums in an artefact
written before mavp recorded them, trusting its files as they are now.

Registered on the app by ``register(...)`` (see the end of ``mavp.cli.main``).
"""

from __future__ import annotations

from pathlib import Path

import typer

StampOpt = typer.Option(False, "--stamp", help="record checksums where they are missing (files written before "
                                               "mavp recorded them), trusting the files as they are now")


def register(policy_app: typer.Typer, map_app: typer.Typer, dataset_app: typer.Typer) -> None:
    @policy_app.command("verify")
    def policy_verify(run: Path = typer.Argument(..., help="training run folder"), stamp: bool = StampOpt):
        """Check every checkpoint of RUN against the sha256 of its files recorded when it was written."""
        from mavp.policy.checkpoint import CheckpointError, list_checkpoints, stamp_checkpoint, verify_checkpoint

        checkpoints = list_checkpoints(run)
        if not checkpoints:
            raise CheckpointError(f"{run}: no finished checkpoint (not a training run, or it never checkpointed)")
        for ckpt in checkpoints:
            if stamp and stamp_checkpoint(ckpt):
                typer.echo(f"{ckpt.name}: checksums recorded (trusting the files as they are)")
            files = verify_checkpoint(ckpt)
            typer.echo(f"{ckpt.name}: ok ({len(files)} files)")

    @map_app.command("verify")
    def map_verify(map_dir: Path = typer.Argument(..., help="map folder"), stamp: bool = StampOpt):
        """Check the map's meta.json content and every file against the sha256 recorded when it was built."""
        from mavp.mapping.layout import MapLayout
        from mavp.mapping.mapfile import load_map, stamp_meta, verify_meta

        if stamp and stamp_meta(MapLayout(map_dir)):
            typer.echo(f"{map_dir}: meta.json's content_sha256 recorded (trusting its content as it is)")
        m = load_map(map_dir, verify=False)
        files = verify_meta(m.layout, m.meta)
        typer.echo(f"{m.path}: meta.json and {len(files)} files: ok")

    @dataset_app.command("verify")
    def dataset_verify(data: Path = typer.Argument(..., help="dataset folder"), stamp: bool = StampOpt):
        """Hash every file of DATA and check it against the sha256 recorded when it was written; one line per
        episode. (Every reader also checks on open.)"""
        from mavp.data import Dataset, DatasetError
        from mavp.data.checksums import stamp_dataset

        dataset = Dataset(data, verify=False)
        if stamp and stamp_dataset(data, dataset.episode_relpaths()):
            typer.echo(f"{data}: checksums recorded (trusting the files as they are)")
            dataset = Dataset(data, verify=False)
        meta, files, problems = dataset.verify()
        for index in files:
            typer.echo(f"episode {index}: " + (f"ok ({len(files[index])} files)" if problems[index] is None
                                               else f"FAILED {problems[index]}"))
        typer.echo(f"meta/: {'ok' if meta is None else 'FAILED ' + meta}")
        bad = {i: why for i, why in problems.items() if why is not None}
        if meta is not None or bad:
            first = meta if meta is not None else f"episode {min(bad)}: {bad[min(bad)]}"
            raise DatasetError(f"{data}: {len(bad)} of {len(files)} episode(s) and "
                               f"{'the' if meta else 'no'} meta/ files failed verification ({first})")
