"""The one error type of the assembly planner."""

from __future__ import annotations

from bricks.errors import LiquifabError


class AssemblyError(LiquifabError):
    """An assembly cannot be built as given. ``str()`` names the bricks (name and position) and faces involved.

    ``problems`` holds one message per problem found; ``bricks`` the names of the bricks they name.
    """

    def __init__(self, problems: list[str] | str, bricks: tuple[str, ...] = ()):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        self.bricks = tuple(bricks)
        shown = self.problems[:20]
        more = len(self.problems) - len(shown)
        text = "\n".join(shown) + (f"\n… and {more} more" if more > 0 else "")
        super().__init__(text)
