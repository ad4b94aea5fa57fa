"""The one-click lessons (:mod:`app.sim.lessons`): the list, and a setting shown."""

from __future__ import annotations

from fastapi import APIRouter, Depends

from app.sim import lessons
from app.sim.protocol import Runner
from app.web.deps import GUARDED, runner_of
from app.web.schemas.lessons import LessonIn, LessonOut

router = APIRouter()


@router.get("/api/lessons")
def get_lessons() -> list[dict]:
    """The one-click scenes: each a caption and two settings, A and B (config patches,
    and a fault where the lesson has one)."""
    return [les.to_dict() for les in lessons.LESSONS]


@router.post("/api/lesson", response_model=LessonOut, dependencies=GUARDED)
def post_lesson(body: LessonIn, runner: Runner = Depends(runner_of)) -> LessonOut:
    """Show setting A or B of a lesson: its config (every field it names), then its
    fault. An unknown lesson is a 422 and changes nothing."""
    return LessonOut(**lessons.start(runner, body.name, body.variant))
