"""The terms each generated character is shared under: VRM meta of both versions.

Every character gets a license drawn from its own seeded stream (the hairstyle's draws are
untouched), written as VRoid Hub exports write it, beside what a reader must make of it:
each permission true, false or unknown. The expectations are stated here, table by table,
not derived by the pipeline's reader.
"""

from __future__ import annotations

import numpy as np

AUTHOR = "AnimeHair synthesize"
VRM1_LICENSE = "https://vrm.dev/licenses/1.0/"

#: VRM 0.x licenseName -> (redistribution, modification, credit required, license url)
VRM0_LICENSES = {
    "CC0": (True, True, False, "https://creativecommons.org/publicdomain/zero/1.0/"),
    "CC_BY": (True, True, True, "https://creativecommons.org/licenses/by/4.0/"),
    "CC_BY_NC": (True, True, True, "https://creativecommons.org/licenses/by-nc/4.0/"),
    "CC_BY_ND": (True, False, True, "https://creativecommons.org/licenses/by-nd/4.0/"),
    "Redistribution_Prohibited": (False, None, None, None),
    "Other": (None, None, None, "https://example.org/terms"),
}
#: VRM 1.0 modification -> allow_modification
VRM1_MODIFICATION = {
    "prohibited": False,
    "allowModification": True,
    "allowModificationRedistribution": True,
}
#: VRM 1.0 commercialUsage -> allow_commercial
VRM1_COMMERCIAL = {"personalNonProfit": False, "personalProfit": True, "corporation": True}


def draw_terms(seed: int, index: int, *, vrm0: bool, title: str) -> tuple[dict, dict]:
    """The VRM meta of one character and the provenance a reader must find in it."""
    rng = np.random.default_rng([seed, index, 0x7E4A5])  # a stream of its own
    if vrm0:
        name = str(rng.choice(list(VRM0_LICENSES)))
        commercial = str(rng.choice(["Allow", "Disallow"]))
        redist, modify, credit, url = VRM0_LICENSES[name]
        meta = {
            "title": title,
            "author": AUTHOR,
            "licenseName": name,
            "commercialUssageName": commercial,
            "otherLicenseUrl": url if name == "Other" else "undefined",
            "allowedUserName": "Everyone",
        }
        expected = {
            "license": name,
            "allow_redistribution": redist,
            "allow_modification": modify,
            "allow_commercial": False if "_NC" in name else commercial == "Allow",
            "credit_required": credit,
            "license_url": url,
        }
        return meta, {"title": title, "authors": AUTHOR, **expected}
    redist = bool(rng.random() < 0.6)
    modification = str(rng.choice(list(VRM1_MODIFICATION)))
    commercial = str(rng.choice(list(VRM1_COMMERCIAL)))
    credit = str(rng.choice(["required", "unnecessary"]))
    meta = {
        "name": title,
        "authors": [AUTHOR],
        "licenseUrl": VRM1_LICENSE,
        "avatarPermission": "everyone",
        "allowRedistribution": redist,
        "modification": modification,
        "commercialUsage": commercial,
        "creditNotation": credit,
    }
    expected = {
        "title": title,
        "authors": AUTHOR,
        "license": "VRM Public License 1.0",
        "allow_redistribution": redist,
        "allow_modification": VRM1_MODIFICATION[modification],
        "allow_commercial": VRM1_COMMERCIAL[commercial],
        "credit_required": credit == "required",
        "license_url": VRM1_LICENSE,
    }
    return meta, expected
