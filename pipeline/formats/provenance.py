"""Where a hairstyle comes from and under which terms: the VRM meta, normalized.

- VRM 0.x, ``extensions.VRM.meta``: ``title``, ``author``, ``licenseName`` (one of
  ``Redistribution_Prohibited``, ``CC0``, ``CC_BY``, ``CC_BY_NC``, ``CC_BY_SA``,
  ``CC_BY_NC_SA``, ``CC_BY_ND``, ``CC_BY_NC_ND``, ``Other``), ``commercialUssageName``
  (``Allow`` | ``Disallow``), ``otherLicenseUrl``;
- VRM 1.0, ``extensions.VRMC_vrm.meta``: ``name``, ``authors``, ``licenseUrl``,
  ``allowRedistribution``, ``modification`` (``prohibited`` | ``allowModification`` |
  ``allowModificationRedistribution``), ``commercialUsage`` (``personalNonProfit`` |
  ``personalProfit`` | ``corporation``), ``creditNotation`` (``required`` |
  ``unnecessary``), ``otherLicenseUrl``;
- any glTF: ``asset.generator``, ``asset.copyright`` (as the authors when no meta names
  them).

Each permission is True, False or None (the file does not say). The meta is JSON only:
no thumbnail or other image is ever read.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, fields

import schemas

#: permissions a license gate may require, and the field that grants each
PERMISSIONS = {
    "redistribution": "allow_redistribution",
    "modification": "allow_modification",
    "commercial": "allow_commercial",
}
#: values exporters write for "nothing" (the Blender VRM add-on writes "undefined")
_NOTHING = {"", "undefined", "null", "none", "n/a"}
CC_URL = "https://creativecommons.org/licenses/{}/4.0/"
CC0_URL = "https://creativecommons.org/publicdomain/zero/1.0/"


@dataclass(frozen=True)
class Provenance:
    title: str | None = None
    authors: str | None = None
    license: str | None = None
    allow_redistribution: bool | None = None
    allow_modification: bool | None = None
    allow_commercial: bool | None = None
    credit_required: bool | None = None
    license_url: str | None = None
    generator: str | None = None

    def row(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


UNKNOWN = Provenance()
assert tuple(f.name for f in fields(Provenance)) == schemas.PROVENANCE_NAMES


def _text(value) -> str | None:
    if isinstance(value, list):
        parts = [t for v in value if (t := _text(v))]
        return "; ".join(parts) if parts else None
    if not isinstance(value, str | int | float) or isinstance(value, bool):
        return None
    text = str(value).strip()
    return None if text.lower() in _NOTHING else text[:500]


def _vrm0(meta: dict) -> dict:
    name = _text(meta.get("licenseName"))
    other_url = _text(meta.get("otherLicenseUrl"))
    cc = name.upper() if name and name.upper().startswith("CC") else None
    out = {"title": _text(meta.get("title")), "authors": _text(meta.get("author"))}
    out["license"] = name
    if cc == "CC0":
        out.update(allow_redistribution=True, allow_modification=True, credit_required=False)
        out["license_url"] = CC0_URL
    elif cc:
        out.update(
            allow_redistribution=True, allow_modification="_ND" not in cc, credit_required=True
        )
        out["license_url"] = CC_URL.format(cc[3:].replace("_", "-").lower())
    elif name == "Redistribution_Prohibited":
        out["allow_redistribution"] = False
    commercial = _text(meta.get("commercialUssageName"))
    if commercial in ("Allow", "Disallow"):
        out["allow_commercial"] = commercial == "Allow"
    if cc and "_NC" in cc:
        out["allow_commercial"] = False
    out.setdefault("license_url", other_url)
    return out


def _vrm1(meta: dict) -> dict:
    out = {"title": _text(meta.get("name")), "authors": _text(meta.get("authors"))}
    url = _text(meta.get("licenseUrl"))
    out["license"] = "VRM Public License 1.0" if url and "vrm.dev/licenses/1.0" in url else url
    out["license_url"] = _text(meta.get("otherLicenseUrl")) or url
    if isinstance(meta.get("allowRedistribution"), bool):
        out["allow_redistribution"] = meta["allowRedistribution"]
    mod = meta.get("modification")
    if mod in ("prohibited", "allowModification", "allowModificationRedistribution"):
        out["allow_modification"] = mod != "prohibited"
    use = meta.get("commercialUsage")
    if use in ("personalNonProfit", "personalProfit", "corporation"):
        out["allow_commercial"] = use != "personalNonProfit"
    credit = meta.get("creditNotation")
    if credit in ("required", "unnecessary"):
        out["credit_required"] = credit == "required"
    return out


def read_provenance(doc: dict) -> Provenance:
    """The normalized provenance of a glTF document's JSON (any shape, never raises)."""
    ext = doc.get("extensions") if isinstance(doc.get("extensions"), dict) else {}
    asset = doc.get("asset") if isinstance(doc.get("asset"), dict) else {}
    vrm1 = ext.get("VRMC_vrm") if isinstance(ext.get("VRMC_vrm"), dict) else {}
    vrm0 = ext.get("VRM") if isinstance(ext.get("VRM"), dict) else {}
    if isinstance(vrm1.get("meta"), dict):
        found = _vrm1(vrm1["meta"])
    elif isinstance(vrm0.get("meta"), dict):
        found = _vrm0(vrm0["meta"])
    else:
        found = {}
    found["generator"] = _text(asset.get("generator"))
    if not found.get("authors"):
        found["authors"] = _text(asset.get("copyright"))
    return Provenance(**{k: v for k, v in found.items() if v is not None})


def license_refusal(prov: Provenance, require: list[str] | tuple[str, ...]) -> str | None:
    """Why a file's terms fail the required permissions (unknown fails too), or None."""
    missing = [
        f"{p} {'not allowed' if getattr(prov, PERMISSIONS[p]) is False else 'not stated'}"
        for p in require
        if getattr(prov, PERMISSIONS[p]) is not True
    ]
    if not missing:
        return None
    return f"license {prov.license or 'unknown'}: " + ", ".join(missing)


#: the columns of :func:`terms_summary`
TERMS_HEADER = ["license", "redistribution", "modification", "commercial", "credit", "hairstyles"]


def _tri(value: bool | None) -> str:
    return {True: "yes", False: "no", None: "unknown"}[value]


def terms_summary(rows: list[dict]) -> list[list]:
    """One row per combination of license and permissions among report ``rows``, with
    how many hairstyles have it (``TERMS_HEADER``), sorted."""
    terms = Counter(
        (
            r["license"] or "unknown",
            _tri(r["allow_redistribution"]),
            _tri(r["allow_modification"]),
            _tri(r["allow_commercial"]),
            _tri(r["credit_required"]),
        )
        for r in rows
    )
    return [[*k, n] for k, n in sorted(terms.items())]
