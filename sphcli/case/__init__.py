"""Case files: schema, loading/validation, and the resolved TOML written to run dirs."""
from sphcli.case.load import CaseError, case_to_dict, case_to_toml, load_case, load_case_text
from sphcli.case.schema import Case

__all__ = ["Case", "CaseError", "load_case", "load_case_text", "case_to_toml", "case_to_dict"]
