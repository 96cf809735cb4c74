"""Pictures of a touch session: mesh at the estimate, contacts, candidate rays by score."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import BackendError, InputError
from .geometry.pose import Pose
from .objects.display import display_mesh
from .objects.model import ObjectModel
from .planning.proposal import Proposal
from .report.replay import UNIT, encode_evidence, encode_frame
from .session import LibrarySession, TouchSession

__all__ = ["plot_session", "session_scene"]

#: Faces drawn at most: a PNG draws fast with a few thousand; plotly's WebGL takes many more.
STATIC_FACES = 6000
HTML_FACES = 40000

FloatArray = NDArray[np.float64]


def session_scene(
    session: TouchSession | LibrarySession, proposal: Proposal | None = None, revision: str = ""
) -> dict[str, Any]:
    """A session as the pages' scene (:mod:`activetouch.report.replay`'s format): its evidence,
    its estimate with its modes, and ``proposal``, the touch proposed at this evidence, if any.

    A library session shows its most probable object, with that object's probability.
    """
    extra: dict[str, Any] = {}
    if isinstance(session, LibrarySession):
        library = session.estimate
        estimate: Any = None if library is None else library.estimate
        evidence = session.sessions[0].evidence
        if library is not None:
            extra["object_probability"] = float(library.probability)
    else:
        estimate, evidence = session.estimate, session.evidence
    frame = encode_frame(estimate, proposal, len(evidence.contacts), evidence.misses, **extra)
    return {
        "object": session.model.name,
        "unit": UNIT,
        "truth": None,
        **encode_evidence(evidence),
        "false": [],
        "frames": [frame],
        "revision": revision,
    }


def _ray_segments(proposal: Proposal) -> tuple[FloatArray, FloatArray]:
    cands = proposal.candidates
    return cands.origins, cands.contacts


def plot_session(
    model: ObjectModel, pose: Pose, contacts: FloatArray, proposal: Proposal | None, path: str | Path
) -> Path:
    """Draw the session to ``path``: ``.png`` (matplotlib) or ``.html`` (plotly, interactive).

    Shows the mesh at ``pose``, the contacts, every candidate ray from its origin to
    its predicted contact coloured by score, and the chosen ray in red.
    """
    file = Path(path)
    suffix = file.suffix.lower()
    if file.is_dir():
        raise InputError(f"--plot names a folder, {str(file)!r}; give a file such as scene.png")
    if not file.parent.is_dir():
        raise InputError(f"--plot: the folder {str(file.parent)!r} does not exist")
    if suffix == ".html":
        return _plot_html(model, pose, contacts, proposal, file)
    if suffix in (".png", ".pdf", ".svg"):
        return _plot_static(model, pose, contacts, proposal, file)
    raise InputError(f"--plot takes a .png, .pdf, .svg or .html file; received {file.name!r}")


def _plot_static(
    model: ObjectModel, pose: Pose, contacts: FloatArray, proposal: Proposal | None, file: Path
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    shown, faces = display_mesh(model, STATIC_FACES)
    vertices = pose.apply(shown)
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    mesh = Poly3DCollection(vertices[faces], alpha=0.25, facecolor="#9aa7b8", edgecolor="none")
    ax.add_collection3d(mesh)
    if len(contacts):
        ax.scatter(*contacts.T, color="black", s=18, label=f"{len(contacts)} contacts", depthshade=False)
    if proposal is not None:
        start, end = _ray_segments(proposal)
        scores = proposal.scores
        span = np.ptp(scores)
        norm = (scores - scores.min()) / span if span > 0 else np.zeros_like(scores)
        lines = Line3DCollection(
            np.stack([start, end], axis=1), colors=plt.get_cmap("viridis")(norm), linewidths=0.6, alpha=0.6
        )
        ax.add_collection3d(lines)
        chosen = np.stack([proposal.origin, proposal.predicted_contact])
        ax.plot(*chosen.T, color="red", lw=3, label=_chosen_label(proposal))
        ax.scatter(*proposal.predicted_contact, color="red", s=40, depthshade=False)
        sm = plt.cm.ScalarMappable(cmap="viridis", norm=plt.Normalize(scores.min(), scores.max()))
        # On its own axes to the right, clear of the 3-D axis labels.
        bar_axes = fig.add_axes((0.87, 0.2, 0.02, 0.6))
        fig.colorbar(sm, cax=bar_axes, label=f"candidate rays: {proposal.criterion} score")
        everything = np.vstack([vertices, start])
    else:
        everything = vertices
    centre = (everything.max(axis=0) + everything.min(axis=0)) / 2
    half = np.max(np.ptp(everything, axis=0)) / 2
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{model.name} at the estimated pose")
    ax.legend(loc="upper left", frameon=False, fontsize=8)
    fig.subplots_adjust(left=0.0, right=0.84)
    fig.savefig(file, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return file


def _chosen_label(proposal: Proposal) -> str:
    """The chosen ray's legend entry, saying why it need not be the best-scoring one."""
    label = f"next touch ({proposal.criterion} score {proposal.score:.3g}"
    if proposal.hit_probability is not None:
        label += f", hits with p = {proposal.hit_probability:.2f})"
        if proposal.criterion != "random" and proposal.score < float(np.max(proposal.scores)):
            label += (
                "\nnot the brightest ray: the best score among rays likely to touch\n"
                "the object under the pose uncertainty"
            )
        return label
    return label + ")"


def _plot_html(
    model: ObjectModel, pose: Pose, contacts: FloatArray, proposal: Proposal | None, file: Path
) -> Path:
    try:
        import plotly.graph_objects as go
    except ImportError:
        raise BackendError(
            "an .html plot needs plotly: run 'pip install plotly' (or use a .png file)"
        ) from None
    shown, faces = display_mesh(model, HTML_FACES)
    vertices = pose.apply(shown)
    data = [
        go.Mesh3d(
            x=vertices[:, 0],
            y=vertices[:, 1],
            z=vertices[:, 2],
            i=faces[:, 0],
            j=faces[:, 1],
            k=faces[:, 2],
            opacity=0.35,
            color="#9aa7b8",
            name=model.name,
        ),
        go.Scatter3d(
            x=contacts[:, 0],
            y=contacts[:, 1],
            z=contacts[:, 2],
            mode="markers",
            marker={"size": 3, "color": "black"},
            name="contacts",
        ),
    ]
    if proposal is not None:
        start, end = _ray_segments(proposal)
        xs, ys, zs, colours = [], [], [], []
        for a, b, score in zip(start, end, proposal.scores, strict=True):
            xs += [a[0], b[0], None]
            ys += [a[1], b[1], None]
            zs += [a[2], b[2], None]
            colours += [score, score, score]
        data.append(
            go.Scatter3d(
                x=xs,
                y=ys,
                z=zs,
                mode="lines",
                name="candidates",
                line={
                    "color": colours,
                    "colorscale": "Viridis",
                    "width": 2,
                    "colorbar": {"title": proposal.criterion},
                },
            )
        )
        chosen = np.stack([proposal.origin, proposal.predicted_contact])
        data.append(
            go.Scatter3d(
                x=chosen[:, 0],
                y=chosen[:, 1],
                z=chosen[:, 2],
                mode="lines+markers",
                line={"color": "red", "width": 8},
                name="next touch",
            )
        )
    fig = go.Figure(data=data)
    fig.update_layout(scene={"aspectmode": "data"}, title=f"{model.name} at the estimated pose")
    fig.write_html(file, include_plotlyjs=True)
    return file
