"""Scoring depal results against ground truth the way the seed paper does (FORMATS.md
section 4), and reports that compare configs side by side.

Library use::

    from framework.evaluation import evaluate, score_scene, write_report
    report = evaluate("data/table1", ["configs/default.yaml", "configs/conventional.yaml"])
    write_report(report, "out/eval")
"""

from framework.evaluation.metrics import SceneScore, failed_scene_score, score_scene
from framework.evaluation.params import EvalParams
from framework.evaluation.report import REPORT_FILES, write_report
from framework.evaluation.runner import EvalReport, evaluate, find_scenes
from framework.evaluation.summary import ConfigSummary, category_order, summarise

__all__ = ["REPORT_FILES", "ConfigSummary", "EvalParams", "EvalReport", "SceneScore", "category_order",
           "evaluate", "failed_scene_score", "find_scenes", "score_scene", "summarise", "write_report"]
