"""The data behind the report's maps (the paper's Fig. 1): actions, regions and certificates.

Everything comes from the swept action table and the certify module:
:func:`~sarob_audit.certify.maps.certificate_map` gives the certificate of every cell centre,
:func:`~sarob_audit.certify.maps.action_regions` the connected same-action regions, and
:func:`~sarob_audit.certify.certify` the l_inf and l_2 certificates of the state drawn with its
balls. A 2-D grid gets one map. A grid with more dimensions gets 2-D slices through chosen
visited states (those with the smallest certificates), for one pair of dimensions: the pair
given with ``--dims``, or else the pair along which those states' witnesses move farthest
(weighted by the norm weights), where the smallest certificates are decided.
"""

from __future__ import annotations

import numpy as np

from sarob_audit.certify.certificate import certify
from sarob_audit.certify.maps import action_regions, certificate_map
from sarob_audit.certify.norms import Norm
from sarob_audit.certify.sweep import ActionTable
from sarob_audit.core.policy import AbstractPolicy
from sarob_audit.core.threat import ThreatModel
from sarob_audit.errors import ConfigError
from sarob_audit.reports.assemble import state_labels
from sarob_audit.reports.model import BallView, FixedDim, Maps, MapSlice, Note, Region
from sarob_audit.serialize import from_json_number

#: Grids up to this many cells get a whole-grid certificate map; larger ones certify slice cells.
WHOLE_MAP_CELLS = 5_000_000

#: Most cells per slice whose centres are certified one by one (continuous or very large grids).
SLICE_CERTIFY_CELLS = 20_000

#: Regions listed in the report.
TOP_REGIONS = 10


def _chosen_rows(doc: dict) -> list[dict]:
    """The smallest-certificate rows that have a witness (finite certificates)."""
    return [r for r in doc["smallest"] if r.get("witness") is not None]


def choose_dims(doc: dict, n: int, weights: np.ndarray) -> tuple[tuple[int, int], str]:
    """The pair of dimensions to draw and why (grids with more than two dimensions)."""
    rows = _chosen_rows(doc)
    if not rows:
        return (
            0,
            1,
        ), "no visited state has a finite certificate, so the first two dimensions are shown"
    move = np.zeros(n)
    for r in rows:
        state = np.array([from_json_number(v) for v in r["state"]])
        witness = np.array([from_json_number(v) for v in r["witness"]])
        move += np.abs(witness - state) / weights
    order = np.argsort(-move, kind="stable")
    i, j = sorted(int(d) for d in order[:2])
    return (i, j), (
        f"dimensions {i} and {j} are where the witnesses of the {len(rows)} smallest-certificate "
        "states move farthest (weighted), so the smallest certificates are decided in this plane"
    )


def check_dims(dims: tuple[int, int], n: int) -> tuple[int, int]:
    i, j = dims
    if i == j or not (0 <= i < n and 0 <= j < n):
        raise ConfigError(f"--dims {i},{j}: need two different dimensions between 0 and {n - 1}")
    return int(i), int(j)


def _plane(values: np.ndarray, cell: np.ndarray, dims: tuple[int, int]) -> np.ndarray:
    """The 2-D plane of an n-D array through ``cell`` along ``dims``, shaped ``(K_x, K_y)``."""
    i, j = dims
    index = [int(c) for c in cell]
    index[i], index[j] = slice(None), slice(None)
    plane = values[tuple(index)]
    return plane.T if i > j else plane


def _plane_cells(grid, cell: np.ndarray, dims: tuple[int, int]) -> np.ndarray:
    """``(K_x * K_y, n)`` indices of the plane's cells, in ``(K_x, K_y)`` C order."""
    i, j = dims
    kx, ky = grid.shape[i], grid.shape[j]
    cells = np.tile(np.asarray(cell, dtype=np.int64), (kx * ky, 1))
    cells[:, i] = np.repeat(np.arange(kx), ky)
    cells[:, j] = np.tile(np.arange(ky), kx)
    return cells


def _threat(norm, weights: np.ndarray, tau: float | None) -> ThreatModel:
    """The document's threat model (``tau`` is ``None`` for discrete actions)."""
    return ThreatModel(Norm.parse(norm), tuple(float(v) for v in weights), tau=tau or 0.0)


def _slice_certificates(policy, table, grid, cell, dims, norm, weights, tau) -> np.ndarray | None:
    cells = _plane_cells(grid, cell, dims)
    if len(cells) > SLICE_CERTIFY_CELLS:
        return None
    certs = certify(policy, grid.cell_centre(cells), _threat(norm, weights, tau), table=table)
    return certs.radius.reshape(grid.shape[dims[0]], grid.shape[dims[1]])


def _ball(policy, table, row: dict, dims, weights, tau) -> BallView:
    state = np.array([from_json_number(v) for v in row["state"]])
    inf = certify(policy, state[None, :], _threat(Norm.INF, weights, tau), table=table)
    l2 = certify(policy, state[None, :], _threat(Norm.L2, weights, tau), table=table)

    def witness(c):
        return tuple(float(v) for v in c.witness[0]) if c.has_witness[0] else None

    action = row["action"]
    return BallView(
        index=int(row["index"]),
        dims=dims,
        state=tuple(float(v) for v in state),
        action=tuple(float(v) for v in action) if isinstance(action, list) else int(action),
        weights=tuple(float(v) for v in weights),
        radius_inf=float(inf.radius[0]),
        witness_inf=witness(inf),
        radius_2=float(l2.radius[0]),
        witness_2=witness(l2),
    )


def build_maps(
    policy: AbstractPolicy,
    table: ActionTable | None,
    doc: dict,
    *,
    dims: tuple[int, int] | None = None,
    slices: int = 3,
) -> tuple[Maps | None, list[Note]]:
    """The maps section for a normalised certify document, and notes about what was left out."""
    grid = policy.grid
    if grid.n < 2:
        return None, [
            Note("info", "Maps were not drawn: they need a grid with at least two dimensions.")
        ]
    if dims is not None:
        dims = check_dims(dims, grid.n)
    if table is None:
        return None, [
            Note(
                "info",
                "Maps were not drawn: they need the swept action table, and certificates were "
                f"searched locally per state instead (the local strategy; the grid has "
                f"{grid.n_cells:.3g} cells).",
            )
        ]
    tm = doc["threat_model"]
    norm = Norm.parse(tm["norm"])
    weights = np.array([from_json_number(v) for v in tm["weights"]])
    tau = None if policy.action.is_discrete else from_json_number(tm.get("tau", 0.0))
    notes: list[Note] = []
    if dims is not None:
        reason = f"dimensions {dims[0]} and {dims[1]} were chosen with --dims"
    elif grid.n == 2:
        dims, reason = (0, 1), "the grid is two-dimensional, so the map shows all of it"
    else:
        dims, reason = choose_dims(doc, grid.n, weights)

    discrete = policy.action.is_discrete
    whole = (
        certificate_map(table, _threat(norm, weights, tau))
        if discrete and grid.n_cells <= WHOLE_MAP_CELLS
        else None
    )
    regions = action_regions(table) if discrete else None
    actions = table.actions if discrete else table.actions[..., 0]

    chosen = _chosen_rows(doc)
    through_rows = chosen[: max(1, slices)] if grid.n > 2 else chosen[:1]
    centre = np.array(grid.shape) // 2
    planes: list[tuple[np.ndarray, int | None]] = []
    seen: set[tuple[int, ...]] = set()
    for r in through_rows:
        cell = np.array(r["cell"], dtype=np.int64)
        key = tuple(np.delete(cell, list(dims)))
        if key not in seen:
            seen.add(key)
            planes.append((cell, int(r["index"])))
    if not planes:
        planes.append((centre, None))
        if grid.n > 2:
            notes.append(
                Note(
                    "info",
                    "The map slice passes through the grid's middle cell: "
                    "no state has a finite certificate.",
                )
            )

    labels = state_labels(policy.env_id, grid.n) or tuple(f"s{k}" for k in range(grid.n))
    out = []
    for cell, through in planes:
        if whole is not None:
            certs = _plane(whole, cell, dims)
        else:
            certs = _slice_certificates(policy, table, grid, cell, dims, norm, weights, tau)
            if certs is None:
                notes.append(
                    Note(
                        "info",
                        "The certificate heatmap was left out: a slice has more than "
                        f"{SLICE_CERTIFY_CELLS:,} cells.",
                    )
                )
        fixed = tuple(
            FixedDim(
                d,
                labels[d],
                int(cell[d]),
                float(grid.edges[d][cell[d]]),
                float(grid.edges[d][cell[d] + 1]),
            )
            for d in range(grid.n)
            if d not in dims
        )
        out.append(
            MapSlice(
                dims=dims,
                x_edges=tuple(float(v) for v in grid.edges[dims[0]]),
                y_edges=tuple(float(v) for v in grid.edges[dims[1]]),
                fixed=fixed,
                through=through,
                actions=np.asarray(_plane(actions, cell, dims)),
                regions=None if regions is None else np.asarray(_plane(regions.labels, cell, dims)),
                certificates=certs,
            )
        )
    if not discrete:
        notes.append(
            Note(
                "info",
                "Same-action regions are drawn for discrete actions only; "
                "the action map shows the first action component.",
            )
        )
    ball = _ball(policy, table, chosen[0], dims, weights, tau) if chosen else None
    return (
        Maps(
            slices=tuple(out),
            dims_reason=reason,
            region_count=0 if regions is None else regions.count,
            regions=tuple(Region(r, a, s) for r, a, s in regions.largest(TOP_REGIONS))
            if regions
            else (),
            ball=ball,
        ),
        notes,
    )
