from tests.campaign.conftest import make_cfg  # noqa: F401  (shared fixture)
