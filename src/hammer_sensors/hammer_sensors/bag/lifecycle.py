"""Behaviour shared by the bag recorder and player nodes: closing on shutdown, pause/resume."""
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


class PauseServices:
    """A node mixin: Trigger handlers for pause and resume; ``RUNNING_WORD`` names the state."""

    RUNNING_WORD = "running"

    def _on_pause(self, request, response):
        self.pause()
        response.success, response.message = True, "paused"
        return response

    def _on_resume(self, request, response):
        self.resume()
        response.success, response.message = True, self.RUNNING_WORD
        return response
