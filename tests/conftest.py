from pathlib import Path

import pytest

CHRONO = Path(__file__).parent / "data" / "chrono"


@pytest.fixture(scope="session")
def chrono_folder() -> Path:
    return CHRONO
