"""The files of an evaluation: checked before any work, each written atomically.

``--json`` and ``--video`` are single files; ``--report DIR`` is a folder (plots, JSON,
``report.html``, the MP4 and GIF) built in a hidden sibling directory and renamed into
place at the end, so nothing half-written stays behind when something fails.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Optional, Union

from dogzilla_gait.atomic import atomic_path, write_json_atomic, write_text_atomic
from dogzilla_gait.errors import ArtifactError, ConfigError
from dogzilla_gait.evaluation import plots
from dogzilla_gait.evaluation.html import render_html
from dogzilla_gait.evaluation.progress import Progress
from dogzilla_gait.evaluation.report import HTML_NAME, JSON_NAME, PARETO_FIGURE, Evaluation

PathLike = Union[str, Path]


def check_outputs(
    json_path: Optional[PathLike],
    video_path: Optional[PathLike],
    report_dir: Optional[PathLike],
    force: bool,
) -> None:
    """Refuse outputs that exist (without ``force``) or have the wrong form, before any work.

    Raises:
        ArtifactError: an output exists already or is a directory where a file is meant.
        ConfigError: the video path does not end in ``.mp4``.
    """
    for label, path in (("--json", json_path), ("--video", video_path)):
        if path is None:
            continue
        p = Path(path)
        if p.is_dir():
            raise ArtifactError(f"{label} {p} is a directory", "give a file path")
        if p.exists() and not force:
            raise ArtifactError(f"{p} exists already", "choose another path or pass --force")
    if video_path is not None and Path(video_path).suffix.lower() != ".mp4":
        raise ConfigError(f"--video {video_path} is not an .mp4 file", "name it e.g. run.mp4")
    if report_dir is not None:
        p = Path(report_dir)
        if p.exists() and not p.is_dir():
            raise ArtifactError(f"--report {p} is a file", "give a directory path")
        if p.exists() and not force:
            raise ArtifactError(
                f"report directory {p} exists already",
                "choose another --report DIR or pass --force to replace it",
            )


def read_pareto(path: PathLike, report_dir: Optional[PathLike]) -> Dict[str, Any]:
    """A ``pareto.json`` for the report, checked before any work.

    Raises:
        ConfigError: there is no report to add it to.
        ArtifactError: the file is unreadable or not a pareto.json.
    """
    from dogzilla_gait.train.artifacts import read_json
    from dogzilla_gait.train.pareto import KIND

    if report_dir is None:
        raise ConfigError(
            "--pareto adds a section to the report, and no report is written",
            "add --report DIR (or drop --no-report)",
        )
    doc = read_json(path, "pareto file")
    if doc.get("kind") != KIND:
        raise ArtifactError(
            f"{path} is not a pareto.json (kind {doc.get('kind')!r})",
            "pass the pareto.json that `dogzilla-gait pareto` wrote",
        )
    return doc


def _copy_atomic(src: Path, dst: Path) -> None:
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def replace_dir(staging: Path, target: Path) -> None:
    """Move a finished staging directory to ``target``, replacing an old one last."""
    if target.exists():
        trash = Path(tempfile.mkdtemp(prefix=f".{target.name}.old.", dir=target.parent))
        os.replace(target, trash / target.name)
        os.replace(staging, target)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(staging, target)


def write_report_dir(
    evaluation: Evaluation,
    directory: Path,
    title: str,
    progress: bool = True,
    pareto: Optional[Dict[str, Any]] = None,
) -> Dict[str, List[str]]:
    """Write the plots, the JSON and ``report.html`` into ``directory`` (which exists).

    The MP4 and GIF are expected in ``directory`` already (rendered there). ``pareto``, a
    ``pareto.json`` document, adds its figure and front to the page.

    Returns:
        The figure file names per traced episode label.
    """
    speeds = list(dict.fromkeys(t.target_speed_mps for t in evaluation.traces))
    bar = Progress(4 * len(speeds), "plots", enabled=progress, unit="figure")
    figures: Dict[str, List[str]] = {}
    try:
        for i, speed in enumerate(speeds):
            group = [t for t in evaluation.traces if t.target_speed_mps == speed]
            main = group[-1]
            stem = f"speed{i + 1}"
            names = [
                f"{stem}_feet.png",
                f"{stem}_gait_diagram.png",
                f"{stem}_speed_margin.png",
                f"{stem}_parameters.png",
            ]
            plots.plot_foot_trajectories(main, directory / names[0])
            bar.update()
            plots.plot_gait_diagram(main, directory / names[1])
            bar.update()
            plots.plot_speed_margin(group, directory / names[2])
            bar.update()
            plots.plot_parameters(group, directory / names[3])
            bar.update()
            figures[f"{speed!r}"] = names
    finally:
        bar.close()
    write_json_atomic(directory / JSON_NAME, evaluation.report, overwrite=True)
    if pareto is not None:
        from dogzilla_gait.evaluation.pareto import plot_pareto

        plot_pareto(pareto, directory / PARETO_FIGURE)
    page = render_html(evaluation, figures, title, pareto)
    write_text_atomic(directory / HTML_NAME, page)
    return figures


def write_outputs(
    evaluation: Evaluation,
    work_dir: Path,
    title: str,
    json_path: Optional[PathLike] = None,
    video_path: Optional[PathLike] = None,
    report_dir: Optional[PathLike] = None,
    force: bool = False,
    progress: bool = True,
    pareto: Optional[Dict[str, Any]] = None,
) -> List[Path]:
    """Write what was asked; ``work_dir`` (holding the rendered video) is consumed.

    With ``report_dir`` the work directory becomes the report (it must be a sibling
    created by :func:`make_work_dir`). Returns the paths written.
    """
    written: List[Path] = []
    if video_path is not None:
        if evaluation.video is None:
            raise ArtifactError("no video was rendered", "evaluate with rendering enabled")
        _copy_atomic(evaluation.video, Path(video_path))
        written.append(Path(video_path))
    if json_path is not None:
        write_json_atomic(json_path, evaluation.report, overwrite=force)
        written.append(Path(json_path))
    if report_dir is not None:
        write_report_dir(evaluation, work_dir, title, progress=progress, pareto=pareto)
        replace_dir(work_dir, Path(report_dir))
        written.append(Path(report_dir) / HTML_NAME)
    return written


def make_work_dir(report_dir: Optional[PathLike], video_path: Optional[PathLike]) -> Path:
    """A fresh hidden directory beside the report (or the video), so renames stay atomic."""
    anchor = Path(report_dir) if report_dir is not None else Path(video_path or ".")
    parent = anchor.parent if report_dir is not None or video_path else Path(".")
    parent.mkdir(parents=True, exist_ok=True)
    name = anchor.name or "report"
    work = Path(tempfile.mkdtemp(prefix=f".{name}.tmp.", dir=parent))
    work.chmod(0o755)  # it becomes the report folder: readable like any other
    return work
