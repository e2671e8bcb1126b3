"""The Ray ES evaluator: one actor per worker, each a ``MemberRunner`` for a chunk of pairs.

``ray_address=None`` starts a local Ray instance; ``"auto"`` or ``"HOST:PORT"`` joins a running
cluster (``scn.raylink``: an address that does not answer within ``connect_timeout`` seconds is
reported, not waited on). The workers are started before the first generation, so a node that
cannot build the env (an extra missing there) fails the run at once with the node's one-line
message. A worker that dies mid-generation is restarted by Ray and its chunk is
run again (``max_restarts`` / ``max_task_retries``); evaluation is deterministic, so the
generation's result is the one it would have been.

Fault injection for tests: if the environment variable ``SCN_RAY_KILL_FILE`` names an existing
file, the first worker to see it deletes it and exits abruptly in the middle of its chunk.
"""

from __future__ import annotations

import os

import numpy as np

from scn import raylink
from scn.errors import ScnError
from scn.trainers.evaluators import Evaluator, MemberResults, MemberRunner, Task, split_members

KILL_FILE_ENV = "SCN_RAY_KILL_FILE"


class _Worker:
    def __init__(self, env_id: str, policy_spec: str):
        self.runner = MemberRunner(env_id, policy_spec)

    def run(self, task: Task, members: np.ndarray) -> MemberResults:
        kill_file = os.environ.get(KILL_FILE_ENV)
        if kill_file and os.path.exists(kill_file):
            try:
                os.remove(kill_file)
            except FileNotFoundError:
                pass  # another worker took it
            else:
                self.runner.run(task, members[:1])  # some work done, then the process dies
                os._exit(1)
        return self.runner.run(task, members)

    def pid(self) -> int:
        return os.getpid()


class RayEvaluator(Evaluator):
    def __init__(self, env_id: str, policy_spec: str, num_workers: int,
                 address: str | None = None, connect_timeout: float = 10.0):
        raylink.connect(address, max(num_workers, os.cpu_count() or 1), "--es.evaluator ray",
                        connect_timeout)
        import ray

        env = {KILL_FILE_ENV: os.environ[KILL_FILE_ENV]} if KILL_FILE_ENV in os.environ else {}
        actor = ray.remote(num_cpus=1, max_restarts=3, max_task_retries=3)(_Worker)
        self.workers = [actor.options(runtime_env={"env_vars": env}).remote(env_id, policy_spec)
                        for _ in range(num_workers)]
        self._ray = ray
        try:  # a node that cannot build the env (a missing extra) fails here, in one line
            ray.get([w.pid.remote() for w in self.workers])
        except ray.exceptions.RayActorError as e:
            self.close()
            raise ScnError(f"an ES Ray worker could not start: {raylink.actor_error(e)} (every "
                           "Ray node needs scn and the extras of the run: docs/usage.md, "
                           "'Ray cluster')") from e

    def evaluate(self, task: Task) -> MemberResults:
        chunks = split_members(task.population, len(self.workers))
        futures = [w.run.remote(task, c) for w, c in zip(self.workers, chunks, strict=False)]
        try:
            return MemberResults.concat(self._ray.get(futures))
        except self._ray.exceptions.RayError as e:
            raise ScnError(f"Ray workers failed beyond their restarts: {e}") from e

    def close(self) -> None:
        for w in self.workers:
            self._ray.kill(w)
        self.workers = []
