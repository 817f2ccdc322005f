"""Recording PNG frames without a display process: simulated-time trials and replay.

:class:`FrameRecorder` draws snapshots with the same :class:`~.renderer.Renderer`
the subject's window uses and saves ``frame_000001.png``, ... into a folder
(the names :class:`~.runner.DisplayProcess` uses with ``record_frames_dir``), never
overwriting one: a folder that already holds frames is refused, and each frame is
created exclusively.
"""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import UserError
from .snapshot import Snapshot


def refuse_frames_folder(folder: Path | None) -> None:
    """``--record-frames DIR``: a new or empty folder, so that no frame of another recording is
    overwritten or mixed with this one (one line naming the folder otherwise).  Called before a run
    starts, so nothing else is done first."""
    if folder is None or not (folder.exists() or folder.is_symlink()):
        return
    if not folder.is_dir():
        raise UserError(f"--record-frames {folder}: exists and is not a folder")
    if any(folder.iterdir()):
        raise UserError(
            f"--record-frames {folder}: the folder is not empty; frames are never overwritten: "
            f"choose a new or empty folder"
        )


class FrameRecorder:
    def __init__(self, folder: str | Path, lead_width_m: float) -> None:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        import pygame

        from .renderer import Renderer

        self.folder = Path(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UserError(f"cannot create the frames folder {self.folder}: {exc.strerror}") from None
        if any(self.folder.glob("frame_*.png")):
            raise UserError(f"{self.folder} already holds frames; frames are never overwritten: choose another folder")
        self._pygame = pygame
        self.renderer = Renderer(lead_width_m=lead_width_m)
        self.frames = 0

    def add(self, snap: Snapshot) -> Path:
        self.frames += 1
        path = self.folder / f"frame_{self.frames:06d}.png"
        try:
            f = open(path, "xb")  # exclusive: never overwrites a frame, even one written since the check above
        except FileExistsError:
            raise UserError(f"{path} already exists; frames are never overwritten: choose another folder") from None
        except OSError as exc:
            raise UserError(f"cannot write the frame {path}: {exc.strerror}") from None
        with f:
            self._pygame.image.save(self.renderer.draw(snap), f, path.name)
        return path
