"""``basin-atlas build SPEC --store PATH|URL``: build an atlas, or resume it when the store already holds it."""

from __future__ import annotations

# The commands import the atlas and the pipeline inside their functions, so that `basin-atlas --help`
# loads no xarray, numba, dask or matplotlib; these are layers below the CLI, and none dodges a cycle.
import contextlib
import dataclasses
import gc

import click

from ..pipeline.cluster import EXECUTORS
from ._options import AddressType, SizeType, check_store_location, echo_json, json_option, storage_option

__all__ = ["command"]

#: The collector's first threshold while a build runs (Python's default is 700 allocations).
_BUILD_GC_THRESHOLD = 50_000


@click.command("build")
@click.argument("spec_name", metavar="SPEC")
@click.option("--store", required=True, metavar="PATH|URL",
              help="Atlas directory or object-store URL (s3://bucket/atlas.zarr): created if new; a rerun with "
                   "the same spec resumes it. A local path is made absolute before any worker sees it.")
@storage_option
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Tiles computed at once on the local cluster (default: one per core); "
                   "with a [cluster] kind = \"slurm\" spec, the number of SLURM jobs.")
@click.option("--scheduler", default=None, metavar="ADDRESS", type=AddressType(),
              help="Use an existing dask scheduler, e.g. tcp://host:8786.")
@click.option("--break-lock", is_flag=True, default=False,
              help="Take over the lock of an object store whose builder died (its owner is named when refused).")
@click.option("--dry-run", is_flag=True, default=False,
              help="Print tiles, grid points, store size, core-hours from one calibration tile (and the SLURM job "
                   "script); write nothing.")
@click.option("--max-store-size", default=None, metavar="SIZE", type=SizeType(),
              help="Refuse a plan whose store is larger (default 200GB) unless --yes.")
@click.option("--max-memory", default=None, metavar="SIZE", type=SizeType(),
              help="Refuse a plan whose driver memory is larger (default 16GB) unless --yes.")
@click.option("--yes", "confirmed", is_flag=True, default=False, help="Confirm a plan over --max-store-size or --max-memory.")
@click.option("--executor", type=click.Choice(EXECUTORS), default="auto", show_default=True,
              help="auto: a small local build runs on an in-process thread pool, a larger one on a dask "
                   "LocalCluster; dask: always a dask cluster (with its dashboard).")
@click.option("--progress/--no-progress", default=True, show_default=True, help="Progress bar over finished tiles.")
@json_option
def command(spec_name: str, store: str, storage_options: tuple[str, ...], workers: int | None, scheduler: str | None,
            break_lock: bool, dry_run: bool, max_store_size: str | None, max_memory: str | None, confirmed: bool,
            executor: str, progress: bool, as_json: bool) -> None:
    """Build the atlas of SPEC into --store, or resume it.

    SPEC is a built-in spec name (reference, attractor) or the path of a TOML spec file
    (format: workflows/specs/reference.toml). Object-store credentials and the endpoint come from
    the standard AWS environment variables (AWS_ACCESS_KEY_ID, AWS_ENDPOINT_URL, ...) or
    --storage-option; they never enter the spec.
    """
    with _few_collections():
        _build(spec_name, store, storage_options, workers, scheduler, break_lock, dry_run, max_store_size, max_memory,
               confirmed, executor, progress, as_json)


@contextlib.contextmanager
def _few_collections():
    """Fewer passes of Python's garbage collector while a build runs, and none over what it leaves behind.

    Importing numba, zarr and the kernels and loading numba's cached kernels make a few hundred
    thousand long-lived objects, and the collector traverses them again and again (and once more
    as the interpreter exits): about 0.3-0.4 s of CPU in a 1.5 s CLI build at 64 x 64
    (``benchmarks.end_to_end``). A build makes little cyclic garbage, so the first threshold is
    raised while it runs, and what is alive at its end is frozen (``gc.freeze``: kept, never
    traversed), which is all an exiting CLI process still holds.
    """
    threshold = gc.get_threshold()
    gc.set_threshold(max(threshold[0], _BUILD_GC_THRESHOLD), *threshold[1:])
    try:
        yield
    finally:
        gc.set_threshold(*threshold)
        gc.freeze()


def _build(spec_name: str, store: str, storage_options: tuple[str, ...], workers: int | None, scheduler: str | None,
           break_lock: bool, dry_run: bool, max_store_size: str | None, max_memory: str | None, confirmed: bool,
           executor: str, progress: bool, as_json: bool) -> None:
    from ..atlas.stores import parse_storage_options
    from .spec_catalog import load_spec

    check_store_location(store, "--store")
    spec = load_spec(spec_name)
    options = parse_storage_options(storage_options)
    if dry_run:
        _dry_run(spec, store, max_store_size, max_memory, confirmed, as_json)
        return
    # The first tiles compute (the kernel releases the GIL) while the driver's modules are imported.
    from ..pipeline.head_start import head_start

    head = head_start(spec, store, workers=workers, scheduler=scheduler, executor=executor)
    try:
        from ..pipeline import build

        report = build(spec, store, workers=workers, scheduler=scheduler, progress=progress and not as_json,
                       storage_options=options or None, break_lock=break_lock, max_store_size=max_store_size,
                       max_memory=max_memory, confirmed=confirmed, executor=executor, head_start=head)
    finally:
        if head is not None:
            head.close()  # the build closed it if it adopted it; closing again is harmless
    if as_json:
        echo_json(dataclasses.asdict(report))
        return
    click.echo(f"atlas {report.store}: {report.tiles_total} tiles "
               f"({report.tiles_computed} computed, {report.tiles_resumed} resumed) in {report.seconds:.1f} s")
    click.echo(f"spec hash {report.spec_hash}")
    click.echo("label fractions: " + ", ".join(
        f"{name} {fraction:.4f}" for name, fraction in report.label_fractions.items() if fraction))


def _dry_run(spec, store: str, max_store_size, max_memory, confirmed: bool, as_json: bool) -> None:
    """Print the plan's estimate (and a SLURM job script); write nothing, start no cluster."""
    from ..atlas.stores import StoreLocation
    from ..pipeline.estimate import PlanTooLargeError, check_limits, estimate_build, parse_size

    estimate = estimate_build(spec)
    try:
        check_limits(estimate, max_store_bytes=None if max_store_size is None else parse_size(max_store_size),
                     max_memory_bytes=None if max_memory is None else parse_size(max_memory), confirmed=confirmed)
        verdict = None
    except PlanTooLargeError as error:
        verdict = str(error)
    script = None
    if spec.cluster.kind == "slurm":
        from ..pipeline.cluster import slurm_cluster

        with slurm_cluster(spec.cluster.slurm) as cluster:
            script = cluster.job_script()
    location = StoreLocation.of(store).url
    if as_json:
        echo_json({**dataclasses.asdict(estimate), "store": location, "refused": verdict, "job_script": script})
        return
    click.echo(f"dry run for {location} (nothing written)")
    for line in estimate.lines():
        click.echo(line)
    if verdict:
        click.echo(f"a build would be refused: {verdict}")
    if script:
        click.echo("SLURM job script:")
        click.echo(script)
