import json
from pathlib import Path

import numpy as np
import pytest

QUERIES = Path(__file__).resolve().parents[2] / "benchmarks" / "data" / "plan_queries.json"


@pytest.fixture(scope="session")
def queries():
    """The benchmark's shipped queries (straight line collides; torso and arm passages)."""
    out = []
    for q in json.loads(QUERIES.read_text()):
        out.append(
            {
                **q,
                "joints": np.array(q["joints"]),
                "q_start": np.array(q["q_start"]),
                "q_goal": np.array(q["q_goal"]),
            }
        )
    return out
