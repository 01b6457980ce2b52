"""Process-wide JAX and XLA settings: host devices, vector width, the compilation cache.

Nothing here runs on import. XLA reads its flags when JAX's backend starts, so a program
calls these first; the command line does it for every command.
"""

from __future__ import annotations

import os

VECTOR_WIDTH_FLAG = "--xla_cpu_prefer_vector_width"


def use_wide_vectors() -> None:
    """Let XLA:CPU vectorize with 512-bit registers where the CPU has them (AVX-512),
    unless XLA_FLAGS already sets a preferred width.

    LLVM prefers 256 bits on x86 even on AVX-512 CPUs; the engine's elementwise arithmetic
    runs about twice as fast at 512, with bitwise-equal results (tested; measurements in
    docs/benchmarks.md). A CPU without AVX-512 keeps its own widest vectors. Like
    `use_cpu_cores`, it must run before JAX's backend starts.
    """
    flags = os.environ.get("XLA_FLAGS", "").split()
    if not any(f.startswith(VECTOR_WIDTH_FLAG) for f in flags):
        os.environ["XLA_FLAGS"] = " ".join([*flags, f"{VECTOR_WIDTH_FLAG}=512"])


def use_cpu_cores(host_devices: int | None) -> None:
    """Expose the CPU's cores as JAX host devices: `host_devices` if given, else what
    XLA_FLAGS already says, else all cores.

    JAX reads XLA_FLAGS when its backend starts, which in a jaxchair command happens after
    this. On a GPU machine the flag only concerns the host platform and changes nothing.
    Also turns on `use_wide_vectors`.
    """
    use_wide_vectors()
    flag = "--xla_force_host_platform_device_count"
    flags = os.environ.get("XLA_FLAGS", "").split()
    if host_devices is None and any(f.startswith(flag) for f in flags):
        return
    count = host_devices or os.cpu_count() or 1
    kept = [f for f in flags if not f.startswith(flag)]
    os.environ["XLA_FLAGS"] = " ".join([*kept, f"{flag}={count}"])


def enable_compilation_cache() -> str | None:
    """Turn on JAX's persistent compilation cache for this process; returns its folder.

    A repeated command then loads its compiled rollouts instead of compiling them again.
    Folder: `$JAXCHAIR_CACHE_DIR`, else `$XDG_CACHE_HOME/jaxchair/xla` (`~/.cache/...`);
    `JAXCHAIR_NO_CACHE=1` (or true, yes, on) turns it off, and 0, false, no, off or empty
    leave it on; any other value is refused (`ValueError` naming the variable). The cache
    holds executable code: keep it private.
    """
    import jax

    from jaxchair._validate import env_flag

    if env_flag("JAXCHAIR_NO_CACHE"):
        return None
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    path = os.environ.get("JAXCHAIR_CACHE_DIR") or os.path.join(base, "jaxchair", "xla")
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # cache every compile
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return path
