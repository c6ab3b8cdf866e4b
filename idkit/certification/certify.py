"""The certification engine: point checks, Riccati certificates, certified gain boxes, re-checkable cert.json.

:func:`certify` turns a scenario's :class:`~idkit.certification.problem.CertificationProblem`
into the content of ``cert.json``:

* ``conditions``: every paper condition at the design point, float value and
  rigorous arb verdict (:func:`idkit.certification.conditions.check_point`);
* ``riccati``: each Riccati-like equation solved by :func:`idkit.certification.riccati.solve_riccati`
  with its independent checks, an exact certificate of the rounded ``P``
  (:func:`idkit.certification.exact.riccati_certificate`), an exact proof of imaginary-axis
  Hamiltonian eigenvalues when there are some
  (:func:`idkit.certification.exact.hamiltonian_axis_proof`), and the LMI form
  (:func:`idkit.certification.lmi.solve_lmi`);
* ``gain_set``: the largest box of ``box_gains`` around the design point found
  by coordinate ascent on the log-volume (each face pushed out by bisection),
  verified by interval bisection: the box is split (midpoints, dimension
  ``depth mod d``) until :func:`idkit.certification.conditions.check_box` proves every
  condition on every piece (``check_box`` fixes the gains in which a margin is
  provably monotone at their worst end, so most boxes need one piece).  The
  pieces are stored as binary paths so a verifier can rebuild them exactly and
  check that they tile the box (prefix-free code with Kraft sum exactly 1);
  ``faces`` says what bounds each face, decided on the certified box itself
  (:func:`box_faces`: that face moved outwards, the others as certified: a
  condition with its witness, the pull-back margin, the search limit, the
  scenario's box limit);
* ``verdict``: ``certified`` (every condition proved, every Riccati equation
  has an exactly verified positive-definite stabilising solution, every
  closed-loop matrix exactly Hurwitz), ``refuted`` (a condition is disproved
  rigorously, or a Riccati equation provably has no stabilising solution, or
  its stabilising solution is not positive definite), else ``inconclusive``;
* ``scenario``, ``design_data``, ``plant_parameters``, ``identified``,
  ``idkit_version``: what the certificate was derived from;
* ``deviations``: every value of ``design_data`` that differs from the named design file
  (``--set`` overrides), with the file's value (:func:`idkit.certification.sources.design_deviations`);
  ``null`` when the problem was not read from a design file;
* ``assumptions``: what the scenario assumes rather than proves (an a-priori constant, a bound
  taken from the paper), each with how to certify without it;
* ``findings``: plain sentences;
* ``plots``: the bare file names of the slice plots written (``--plots DIR``);
* ``integrity``: SHA-256 of the canonical JSON of everything else.

:func:`verify_certificate` (:mod:`idkit.certification.verify`) rebuilds the
problem from the embedded design and re-proves every claim; the hash only
detects careless edits (anyone can recompute it).
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from idkit.certification.boxes import (BOX_METHOD, BOX_NOTE, FACE_DEPTH, FACE_KINDS, FACE_LEAVES, NO_BOX_FAILING,
                                       NO_BOX_FOUND, SEARCH_SPAN, box_faces, box_leaves, face_box, face_note,
                                       face_target, find_box, proved_reason, verify_box)
from idkit.certification.claims import (CERT_VERSION, RICCATI_RTOL, canonical_hash, certificate_findings,
                                        closed_loop_check, exact_relative_residual, idkit_version, riccati_data,
                                        riccati_entry, riccati_status, verdict_of)
from idkit.certification.conditions import check_point
from idkit.certification.problem import CertificationProblem
from idkit.jsonio import to_jsonable

# the box search and the claims live in boxes.py and claims.py; their names stay importable from here
__all__ = ["certify", "verify_certificate", "verify_box", "find_box", "box_leaves", "box_faces", "face_box",
           "face_target", "face_note", "plot_slices", "riccati_data", "exact_relative_residual", "closed_loop_check",
           "certificate_findings", "proved_reason", "RICCATI_RTOL", "NO_BOX_FAILING", "NO_BOX_FOUND", "canonical_hash",
           "CERT_VERSION", "SEARCH_SPAN", "FACE_DEPTH", "FACE_LEAVES", "BOX_METHOD", "BOX_NOTE", "FACE_KINDS",
           "riccati_entry", "riccati_status", "plot_names"]


# ----------------------------------------------------------------------------------------------- certify
def certify(problem: CertificationProblem, *, box: bool = True, max_depth: int | None = None, max_leaves: int = 4096,
            lmi: bool = True, plot_dir: str | Path | None = None) -> dict[str, Any]:
    """Certify one design: the content of ``cert.json``.

    Parameters
    ----------
    problem : CertificationProblem
        From the scenario's ``certification(design, identified)``; its ``origin``
        (scenario, design, identified ranges) is embedded so that
        :func:`idkit.certification.verify.verify_certificate` can rebuild it.
    box : bool
        Search and verify a gain box (needs ``problem.box_gains``).
    max_depth, max_leaves : int
        Limits of the final bisection verification (default depth ``16 d``
        for ``d`` box gains).
    lmi : bool
        Also solve the LMI form of each Riccati equation.
    plot_dir : path, optional
        Write 2-D slice plots (PNG) there.

    Returns
    -------
    dict
        ``version, idkit_version, scenario, design_data, plant_parameters, identified, deviations,
        design, verdict, conditions, riccati, gain_set, findings, assumptions, extra, point, integrity``
        (see the module docstring).
    """
    point = dict(problem.point)
    conds_out = []
    for c in problem.conditions:
        d = check_point(c, point).to_dict()
        d.update({"strict": c.strict, "source": c.source})
        conds_out.append(d)
    ric_out = [riccati_entry(rp, lmi=lmi) for rp in problem.riccati]
    all_hold = all(c["holds"] is True for c in conds_out)
    gain_set = _gain_set(problem, all_hold, box=box, max_depth=max_depth, max_leaves=max_leaves)
    findings = certificate_findings(conds_out, ric_out, gain_set, problem.findings)
    cert: dict[str, Any] = {
        "version": CERT_VERSION, "idkit_version": idkit_version(), "design": problem.design,
        **_origin_fields(problem),
        "verdict": verdict_of([c["holds"] for c in conds_out] + [riccati_status(r)[0] for r in ric_out]),
        "point": {k: (v if isinstance(v, str) else float(v)) for k, v in point.items()},
        "conditions": conds_out, "riccati": ric_out, "gain_set": gain_set, "findings": findings,
        "assumptions": list(problem.assumptions), "extra": dict(problem.extra),
    }
    if plot_dir is not None and problem.box_gains:
        cert["plots"] = plot_names(plot_slices(problem, gain_set.get("box"), plot_dir))
    cert = to_jsonable(cert)
    cert["integrity"] = {"sha256": canonical_hash(cert), "scope": "canonical JSON of every other field"}
    return cert


def _gain_set(problem: CertificationProblem, all_hold: bool, *, box: bool, max_depth: int | None,
              max_leaves: int) -> dict[str, Any]:
    """The ``gain_set`` entry: the box searched (:func:`find_box`), proved (:func:`verify_box`), its faces."""
    point = dict(problem.point)
    gains = list(problem.box_gains)
    gain_set: dict[str, Any] = {"gains": gains, "box": None, "verified": False}
    if not (box and gains):
        return gain_set
    if not all_hold:
        gain_set["reason"] = NO_BOX_FAILING
        return gain_set
    search: list[dict[str, Any]] = []
    found = find_box(problem.conditions, point, gains, problem.box_limits, faces=search)
    if found is None:
        gain_set["reason"] = NO_BOX_FOUND
        return gain_set
    depth = 16 * len(gains) if max_depth is None else max_depth
    vb = verify_box(problem.conditions, point, found, gains, max_depth=depth, max_leaves=max_leaves)
    faces = box_faces(problem.conditions, point, found, gains, problem.box_limits, search) if vb["verified"] else []
    gain_set.update({
        "box": {g: [float(lo), float(hi)] for g, (lo, hi) in found.items()},
        "box_exact": {g: [str(lo), str(hi)] for g, (lo, hi) in found.items()},
        "verified": vb["verified"], "reason": vb["reason"], "split_order": gains,
        "leaves": vb["leaves"], "max_depth": depth, "faces": faces, "method": BOX_METHOD, "note": BOX_NOTE,
    })
    return gain_set


def _origin_fields(problem: CertificationProblem) -> dict[str, Any]:
    """What the certificate was derived from: scenario, design, plant table, identified ranges, deviations, files."""
    from idkit.certification.sources import user_file_hashes

    origin = problem.origin
    design = origin.design if origin is not None and isinstance(origin.design, Mapping) else None
    out: dict[str, Any] = {
        "scenario": origin.scenario if origin else None,
        "design_data": origin.design if origin else None,
        "plant_parameters": design.get("plant") if design is not None else None,
        "identified": ({k: [lo, hi] for k, (lo, hi) in origin.identified.items()}
                       if origin and origin.identified is not None else None),
        "deviations": to_jsonable(origin.deviations) if origin is not None and origin.deviations is not None
        else None,
    }
    if design is not None:
        # the user files (plant, scenario, result, CSV) by content: verify --design compares these, not paths
        out["user_file_sha256"] = user_file_hashes(to_jsonable(design))
    return out


def plot_names(paths: Sequence[Any]) -> list[str]:
    """The ``plots`` field: the bare file names of the PNGs written (the folder is the user's ``--plots``).

    Parameters
    ----------
    paths : sequence of path
        The files :func:`plot_slices` wrote.
    """
    return [Path(str(p)).name for p in paths]


# ----------------------------------------------------------------------------------------------- verify
def verify_certificate(cert: Mapping[str, Any], *, design_data: Mapping[str, Any] | None = None,
                       source: str | None = None, **kwargs: Any) -> list[str]:
    """Re-derive a certificate from its embedded design (see :func:`idkit.certification.verify.verify_certificate`).

    Parameters
    ----------
    cert : mapping
        The parsed certificate.
    design_data : mapping, optional
        Canonical design data the embedded design must equal (compared before anything is built).
    source : str, optional
        File name for error messages.
    **kwargs
        ``identified``, ``user_design``, ``notes`` of :func:`idkit.certification.verify.verify_certificate`.
    """
    from idkit.certification.verify import verify_certificate as _verify

    return _verify(cert, design_data=design_data, source=source, **kwargs)


# ----------------------------------------------------------------------------------------------- plots
def plot_slices(problem: CertificationProblem, box: Mapping[str, Sequence[float]] | None, out_dir: str | Path,
                *, n_grid: int = 120, max_pairs: int = 6) -> list[str]:
    """2-D slices of the feasible region (float margins) for pairs of box gains, with the point and the box.

    Each slice varies two gains, the others fixed at the design point, and is
    drawn by :func:`idkit.reporting.slices.plot_gain_slices` (log axes for
    positive gains, the failing conditions named in each infeasible region).

    Parameters
    ----------
    problem : CertificationProblem
        Its conditions, design point and ``box_gains`` (the pairs are taken in that order).
    box : mapping or None
        The certified box ``gain -> (lo, hi)`` drawn as a rectangle, or None.
    out_dir : path
        Directory for the PNG files (created if missing).
    n_grid : int
        Grid points per axis of each slice.
    max_pairs : int
        At most this many gain pairs are drawn.

    Returns
    -------
    list of str
        The PNG paths written (``<design>_slice_<a>_<b>.png``).
    """
    from idkit.reporting.slices import plot_gain_slices  # drawing lives in reporting (log axes, failing conditions)

    return plot_gain_slices(problem, box, out_dir, n_grid=n_grid, max_pairs=max_pairs)
