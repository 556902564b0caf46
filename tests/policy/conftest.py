"""Policy tests run torch on one thread: the machine's two cores are shared."""

from tests.helpers.torch_threads import one_torch_thread  # noqa: E402,F401  (autouse)
