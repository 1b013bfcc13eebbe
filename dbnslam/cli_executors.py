"""``--executor`` of the commands that run many independent runs: where they run.

``local`` (the default: the toolkit's own worker processes), ``serial`` (this process),
``dask://HOST:PORT`` (a Dask scheduler; ``--scheduler tcp://HOST:PORT`` is the same),
``slurm`` (one SLURM job array through submitit; ``--slurm KEY=VALUE,...`` passes submitit's
options: ``partition``, ``time``, ``mem``... become ``slurm_partition`` ...; its generic ones,
``timeout_min``, ``mem_gb``, ``cpus_per_task``, ``nodes``, as they are) and ``submitit-local``
(submitit's local mode: SLURM's code path on this machine, no cluster needed).  Nothing of Dask
or submitit is imported unless asked for; the results are the same, bit for bit, wherever the
runs ran.
"""

from __future__ import annotations

from pathlib import Path

from .errors import DbnslamError

__all__ = ["EXECUTORS", "SCHEDULER_TIMEOUT_S", "dask_client", "executor_from", "slurm_options"]

#: The forms ``--executor`` takes.
EXECUTORS = ("local", "serial", "dask://HOST:PORT", "slurm", "submitit-local")
#: submitit's options that are not SLURM's (passed as they are; the others get ``slurm_``).
_GENERIC = {"timeout_min", "mem_gb", "nodes", "cpus_per_task", "gpus_per_node",
            "tasks_per_node", "stderr_to_stdout", "name"}  # fmt: skip


#: How long ``--scheduler`` waits for the Dask scheduler to answer (seconds).
SCHEDULER_TIMEOUT_S = 10


def dask_client(address: str):
    """A Dask client of the scheduler at ``address`` (``tcp://host:port``), or the toolkit's
    one-line error: an empty or malformed address, or a scheduler that does not answer within
    :data:`SCHEDULER_TIMEOUT_S` seconds."""
    import re

    if not re.fullmatch(
        r"(tcp|tls|ws|wss|inproc)://[^\s/:]+(:\d{1,5})?/?|[^\s/:]+:\d{1,5}", address
    ):
        raise DbnslamError(
            f"--scheduler {address!r}: not a scheduler address; expected tcp://host:port"
        )
    from dask.distributed import Client

    try:
        return Client(address, timeout=SCHEDULER_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError, MemoryError) as exc:
        raise DbnslamError(
            f"--scheduler {address}: no Dask scheduler answered within {SCHEDULER_TIMEOUT_S} s "
            f"({type(exc).__name__}: {str(exc).splitlines()[0][:120] if str(exc) else 'no reply'})"
        ) from None


def slurm_options(text: str | None) -> dict:
    """``"partition=gpu,time=60"`` as submitit's ``update_parameters`` keywords
    (``{"slurm_partition": "gpu", "slurm_time": 60}``); numbers become numbers."""
    out: dict = {}
    for item in filter(None, (text or "").split(",")):
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key or not value.strip():
            raise DbnslamError(f"--slurm {text!r}: expected KEY=VALUE,KEY=VALUE (e.g. "
                               "partition=gpu,time=60)")  # fmt: skip
        value = value.strip()
        for cast in (int, float):
            try:
                value = cast(value)
                break
            except ValueError:
                continue
        out[key if key in _GENERIC or key.startswith("slurm_") else f"slurm_{key}"] = value
    return out


def executor_from(spec: str | None, slurm: str | None, logs: Path):
    """The executor ``spec`` names (module docstring) and how to release it (a callable or
    ``None``); a Dask client waits :data:`SCHEDULER_TIMEOUT_S` for its scheduler; submitit
    writes its job logs under ``logs``."""
    if spec in (None, "local"):
        if slurm:
            raise DbnslamError("--slurm goes with --executor slurm")
        return None, None
    if spec == "serial":
        return "serial", None
    if spec.startswith("dask://"):
        client = dask_client("tcp://" + spec[len("dask://") :])
        return client, client.close
    if spec in ("slurm", "submitit-local"):
        try:
            import submitit
        except ImportError:
            raise DbnslamError(
                f"--executor {spec} needs submitit: pip install 'dbnslam[cluster]'"
            ) from None
        cluster = "slurm" if spec == "slurm" else "local"
        try:
            executor = submitit.AutoExecutor(folder=str(logs), cluster=cluster)
            executor.update_parameters(**slurm_options(slurm))
        except DbnslamError:
            raise
        except Exception as exc:  # noqa: BLE001 - submitit's own refusal, in one line
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            raise DbnslamError(f"--executor {spec}: {type(exc).__name__}: {first}") from None
        return executor, None
    raise DbnslamError(f"--executor {spec!r}: choose from {', '.join(EXECUTORS)}")
