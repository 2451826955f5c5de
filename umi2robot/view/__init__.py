"""Rerun views of a retargeting, a slam output or a dataset episode (`umi2robot view`)."""
