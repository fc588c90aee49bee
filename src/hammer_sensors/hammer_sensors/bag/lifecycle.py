"""Close-on-shutdown behaviour shared by the bag recorder and player nodes."""
from __future__ import annotations


class ClosesOnShutdown:
    """A node mixin: ``close()`` runs on context shutdown and on ``destroy_node()``.

    The class using it defines ``close()`` and registers ``_on_context_shutdown`` with
    ``context.on_shutdown``.
    """

    def _on_context_shutdown(self) -> None:
        # Runs inside Context.shutdown(), with the context's lock held.
        self._context_down = True
        self.close()

    def _ros_logging(self) -> bool:
        """Whether the ROS logger can still be used (not inside or after shutdown)."""
        if getattr(self, "_context_down", False):
            return False
        try:
            return self.context.ok()
        except Exception:
            return False

    def destroy_node(self):
        try:
            self.close()
        finally:
            return super().destroy_node()
