"""Which gymnasium ids a recipe, a dataset or a saved run may name.

gymnasium's ``gym.make("some.module:Env-v0")`` imports ``some.module`` before it looks the
id up: an id read from a recipe or a dataset's metadata could then run any installed
module's import-time code. The package therefore accepts:

- ids already in gymnasium's registry (the package's envs once ``guardian_policy.envs`` is
  imported, and any env the user registered from their own code);
- ``module:id`` ids whose module is ``guardian_policy`` or one of its submodules;
- ``module:id`` ids of other modules only where the user opts in: the ``allow_modules``
  argument of :func:`check_env_id`, or the environment variable
  ``GUARDIAN_POLICY_ENV_MODULES``, a comma-separated list of trusted module names
  (``my_envs,lab.sim``; ``*`` trusts every module).
"""

from __future__ import annotations

import difflib
import os
from collections.abc import Iterable

ENV_MODULES_VAR = "GUARDIAN_POLICY_ENV_MODULES"
"""Environment variable listing the modules a ``module:id`` env id may import."""
PACKAGE = "guardian_policy"


def trusted_env_modules(allow_modules: Iterable[str] = ()) -> set[str]:
    """The modules a ``module:id`` id may import besides the package's own: ``allow_modules``
    and those listed in ``GUARDIAN_POLICY_ENV_MODULES``."""
    listed = {m.strip() for m in os.environ.get(ENV_MODULES_VAR, "").split(",") if m.strip()}
    return listed | set(allow_modules)


def check_env_id(env_id: object, *, name: str = "env_id", allow_modules: Iterable[str] = ()) -> str:
    """``env_id`` if gymnasium may make it without importing an untrusted module.

    Register the package's envs (``import guardian_policy.envs``) before calling: a plain id
    must already be registered.

    Args:
        env_id: the id, as a recipe or a dataset gives it.
        name: what the caller calls it (``"eval.env_id"``, ``"meta/info.json env.id"``).
        allow_modules: modules trusted for ``module:id`` ids, besides ``guardian_policy``
            and ``GUARDIAN_POLICY_ENV_MODULES``.

    Raises:
        TypeError: ``env_id`` is not a string.
        ValueError: an unregistered id, or one that would import an untrusted module.
    """
    # gymnasium loads only when an id is checked
    import gymnasium as gym

    if not isinstance(env_id, str) or not env_id:
        raise TypeError(f"{name} must be a non-empty gymnasium id string. Got {env_id!r}.")
    if ":" in env_id:
        module = env_id.split(":", 1)[0]
        trusted = trusted_env_modules(allow_modules)
        if module == PACKAGE or module.startswith(PACKAGE + ".") or module in trusted or "*" in trusted:
            return env_id
        raise ValueError(
            f"{name} {env_id!r} names the module {module!r}, which gymnasium would import (and so run) "
            f"before making the env. Register the env from your own code and give its plain id, or "
            f"trust the module explicitly: {ENV_MODULES_VAR}={module} (comma-separated modules)."
        )
    if env_id not in gym.registry:
        close = difflib.get_close_matches(env_id, list(gym.registry), n=3)
        hint = f" Did you mean {close}?" if close else ""
        raise ValueError(f"{name} must be a registered gymnasium id. Got {env_id!r}.{hint}")
    return env_id
