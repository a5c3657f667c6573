"""Running independent tasks on a Dask distributed cluster (the optional ``dask`` extra).

Shared by ``squidctl sim sweep --dask`` (chunks of vehicle runs) and ``squidctl cfd sweep
--dask`` (one CFD point per task): the caller's function runs once per argument tuple on the
cluster's workers, results come back in the caller's order, and progress is reported as each
task finishes (in whatever order they finish).  Input problems — the extra not installed, a
scheduler that cannot be reached — are :class:`InputError`, one line for the CLI.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from sim.core.errors import InputError


def require_dask() -> None:
    """:class:`InputError` at once if the ``dask`` extra is not installed (call it before
    starting a progress bar or any work)."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise InputError("--dask needs the optional dependency: pip install 'squidctl[dask]'") \
            from None


def connect(address: str, timeout: str = "5s"):
    """A ``distributed.Client`` for the scheduler at ``address`` (``tcp://HOST:PORT``)."""
    require_dask()
    from distributed import Client

    try:
        return Client(address, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address!r} ({exc})") from None


def map_on_dask(address: str, fn: Callable, arg_tuples: Sequence[tuple],
                progress: Callable[[int, int], None] | None = None) -> list:
    """``[fn(*args) for args in arg_tuples]`` computed on the cluster at ``address``.

    ``progress(done, total)`` is called after each task; a task's exception is raised here
    (the first one to finish failing) and the client is closed either way."""
    client = connect(address)  # first: without the extra this is the one-line error
    from distributed import as_completed

    try:
        futures = {client.submit(fn, *args, pure=False): index
                   for index, args in enumerate(arg_tuples)}
        results: list = [None] * len(futures)
        done = 0
        for future in as_completed(futures):
            results[futures[future]] = future.result()
            done += 1
            if progress is not None:
                progress(done, len(futures))
        return results
    finally:
        client.close()
