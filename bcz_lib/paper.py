"""The paper's reported numbers, transcribed from its LaTeX source (chapters 3, 4, 6 and 7).

Success rates are fractions; each comes with the paper's one standard deviation
of the mean (the number in parentheses), also as a fraction. ``None`` marks a
cell the paper left without one. Sources: Table ``traintasks`` (one-hot,
language and video conditioning on the 21-task family), Table
``holdouttasks`` (language with 1 and with 4-5 distractors, video with 4-5, on
the 28 held-out tasks) and Table ``ablation-results`` (left). These are the
real robots' numbers (except App. B's simulated single-task check); the book prints
them beside its own, never instead of them.
"""

from __future__ import annotations

Rate = tuple[float, float | None]  # (mean, std of the mean)

#: Table traintasks: sentence -> {"onehot", "language", "video"} -> (mean, std).
TRAIN_21: dict[str, dict[str, Rate]] = {
    "knock the eraser over": {"onehot": (0.65, 0.070), "language": (0.91, 0.087), "video": (0.40, 0.219)},
    "knock the bottle over": {"onehot": (0.58, 0.074), "language": (0.71, 0.121), "video": (0.83, 0.152)},
    "pick up the ceramic cup": {"onehot": (0.67, 0.047), "language": (0.56, 0.072), "video": (0.83, 0.152)},
    "pick up the ceramic bowl": {"onehot": (0.65, 0.073), "language": (0.77, 0.117), "video": (0.35, 0.128)},
    "push the ceramic bowl across the table": {"onehot": (0.67, 0.082), "language": (0.58, 0.142), "video": (0.50, 0.354)},
    "place the pepper in the ceramic bowl": {"onehot": (0.33, 0.065), "language": (0.39, 0.115), "video": (0.125, 0.117)},
    "place the ceramic cup in the ceramic bowl": {"onehot": (0.22, 0.065), "language": (0.33, 0.136), "video": (0.66, 0.272)},
    "place the white sponge in the ceramic bowl": {"onehot": (0.43, 0.051), "language": (0.38, 0.067), "video": (0.14, 0.132)},
    "place the bottle in the ceramic bowl": {"onehot": (0.45, 0.053), "language": (0.52, 0.063), "video": (0.43, 0.187)},
    "drag the pepper across the table": {"onehot": (0.55, 0.050), "language": (0.33, 0.082), "video": (0.20, 0.126)},
    "push the eraser across the table": {"onehot": (0.71, 0.047), "language": (0.45, 0.079), "video": (0.0, 0.0)},
    "place the eraser on the white sponge": {"onehot": (0.33, 0.049), "language": (0.30, 0.072), "video": (0.25, 0.153)},
    "place the pepper on the white sponge": {"onehot": (0.36, 0.071), "language": (0.83, 0.108), "video": (0.0, 0.0)},
    "place the pepper in the ceramic cup": {"onehot": (0.30, 0.046), "language": (0.49, 0.076), "video": (0.0, 0.0)},
    "place the ceramic cup over the eraser": {"onehot": (0.09, 0.050), "language": (0.0, 0.0), "video": (0.0, 0.0)},
    "place the white sponge in the ceramic cup": {"onehot": (0.21, 0.069), "language": (0.25, 0.108), "video": (0.14, 0.132)},
    "place the eraser in the ceramic cup": {"onehot": (0.37, 0.048), "language": (0.33, 0.075), "video": (0.20, 0.179)},
    "move the arm in a circular motion": {"onehot": (0.69, 0.067), "language": (0.12, 0.068), "video": (0.0, 0.0)},
    "drag the ceramic bowl in a circle": {"onehot": (0.32, 0.068), "language": (0.0, 0.0), "video": (0.0, 0.0)},
    "wipe the white sponge on the table": {"onehot": (0.29, 0.078), "language": (0.18, 0.092), "video": (0.0, 0.0)},
    "stand the bottle upright": {"onehot": (0.05, 0.035), "language": (0.0, 0.0), "video": (0.0, 0.0)},
}
#: Table traintasks, row "Overall".
TRAIN_21_OVERALL: dict[str, float] = {"onehot": 0.42, "language": 0.40, "video": 0.24}

#: Table holdouttasks: sentence -> {"language_1", "language_4_5", "video_4_5"} -> (mean, std).
HELDOUT: dict[str, dict[str, Rate]] = {
    "place sponge in tray": {"language_1": (0.83, 0.068), "language_4_5": (0.82, 0.092), "video_4_5": (0.22, 0.022)},
    "place grapes in red bowl": {"language_1": (0.87, 0.062), "language_4_5": (0.75, 0.108), "video_4_5": (0.12, 0.078)},
    "place apple in paper cup": {"language_1": (0.30, 0.084), "language_4_5": (0.33, 0.122), "video_4_5": (0.14, 0.078)},
    "wipe tray with sponge": {"language_1": (0.40, 0.089), "language_4_5": (0.0, 0.0), "video_4_5": (0.28, 0.106)},
    "place banana in ceramic bowl": {"language_1": (0.50, 0.158), "language_4_5": (0.75, 0.097), "video_4_5": (0.075, 0.042)},
    "place bottle in red bowl": {"language_1": (0.50, 0.158), "language_4_5": (0.75, 0.097), "video_4_5": (0.0, 0.0)},
    "place grapes in ceramic bowl": {"language_1": (0.70, 0.145), "language_4_5": (0.70, 0.103), "video_4_5": (0.0, 0.0)},
    "place bottle in table surface": {"language_1": (0.0, None), "language_4_5": (0.50, 0.112), "video_4_5": (0.05, 0.035)},
    "place white sponge in purple bowl": {"language_1": (0.70, 0.149), "language_4_5": (0.45, 0.112), "video_4_5": (0.0, 0.0)},
    "place white sponge in tray": {"language_1": (0.50, 0.158), "language_4_5": (0.40, 0.110), "video_4_5": (0.0, 0.0)},
    "place apple in ceramic bowl": {"language_1": (0.30, 0.145), "language_4_5": (0.20, 0.089), "video_4_5": (0.0, 0.0)},
    "place bottle in purple bowl": {"language_1": (0.30, 0.145), "language_4_5": (0.20, 0.089), "video_4_5": (0.0, 0.0)},
    "place banana in ceramic cup": {"language_1": (0.10, 0.095), "language_4_5": (0.0, 0.0), "video_4_5": (0.0, 0.0)},
    "place banana on white sponge": {"language_1": (0.40, 0.155), "language_4_5": (0.0, 0.0), "video_4_5": (0.0, 0.0)},
    "place metal cup in red bowl": {"language_1": (0.0, 0.0), "language_4_5": (0.0, 0.0), "video_4_5": (0.0, 0.0)},
    "pick up grapes": {"language_1": (0.70, 0.145), "language_4_5": (0.65, 0.107), "video_4_5": (0.0, 0.0)},
    "pick up apple": {"language_1": (0.20, 0.127), "language_4_5": (0.55, 0.112), "video_4_5": (0.05, 0.035)},
    "pick up towel": {"language_1": (0.50, 0.158), "language_4_5": (0.428, 0.187), "video_4_5": (0.0, 0.0)},
    "pick up pepper": {"language_1": (0.50, 0.158), "language_4_5": (0.35, 0.107), "video_4_5": (0.125, 0.052)},
    "pick up bottle": {"language_1": (0.40, 0.155), "language_4_5": (0.30, 0.103), "video_4_5": (0.175, 0.060)},
    "pick up the red bowl": {"language_1": (0.30, 0.145), "language_4_5": (0.0, 0.0), "video_4_5": (0.0, 0.0)},
    "drag grapes across the table": {"language_1": (0.0, 0.0), "language_4_5": (0.14, 0.132), "video_4_5": (0.0, 0.0)},
    "wipe table surface with banana": {"language_1": (0.0, 0.0), "language_4_5": (0.10, 0.067), "video_4_5": (0.0, 0.0)},
    "wipe tray with white sponge": {"language_1": (0.20, 0.127), "language_4_5": (0.0, 0.0), "video_4_5": (0.0, 0.0)},
    "wipe ceramic bowl with brush": {"language_1": (0.10, 0.0949), "language_4_5": (0.0, 0.0), "video_4_5": (0.0, 0.0)},
    "push purple bowl across the table": {"language_1": (0.50, 0.158), "language_4_5": (0.30, 0.103), "video_4_5": (0.0, 0.0)},
    "push tray across the table": {"language_1": (0.30, 0.145), "language_4_5": (0.25, 0.097), "video_4_5": (0.0, 0.0)},
    "push red bowl across the table": {"language_1": (0.60, 0.155), "language_4_5": (0.0, 0.0), "video_4_5": (0.0, 0.0)},
}
#: Table holdouttasks, row "Holdout Task Overall".
HELDOUT_OVERALL: dict[str, float] = {"language_1": 0.38, "language_4_5": 0.32, "video_4_5": 0.04}

#: Table ablation-results (left), "place the bottle in the ceramic bowl", real robots (§6.3).
ABLATION_1TASK: dict[str, Rate] = {
    "multi-task, language": (0.52, 0.063),
    "multi-task, one-hot": (0.45, 0.053),
    "single-task, 1000 demos": (0.05, 0.028),
    "multi-task, one-hot, N = 1": (0.03, 0.023),  # "no adaptive state-diff"
}
#: table:ablation-results, right: equal data, 100 % expert demonstrations vs 50 % expert + 50 % HG-DAgger.
ABLATION_HGDAGGER: dict[tuple[str, str], Rate] = {
    ("1task", "expert"): (0.27, 0.052), ("1task", "hgdagger"): (0.53, 0.058),
    ("8task", "expert"): (0.23, 0.042), ("8task", "hgdagger"): (0.47, 0.052),
}
#: App. B, "Inter-task Variability": single-task BC on the same task in the paper's simulation.
SIM_SINGLE_TASK: dict[str, Rate] = {
    "fixed scene, 37 demos": (0.972, 0.007),
    "randomised scenes, 40 demos": (0.56, 0.022),
}

#: Table video-batch (App. E): video accuracy of the language-loss-only encoder, by batch composition.
VIDEO_BATCH: dict[str, float] = {"task": 0.84, "50-50": 0.80, "uniform": 0.74}

#: Table rebuttaltasks (App. M): held-out success, video-conditioned BC-Z vs a TecNet embedding (4-5 distractors).
REBUTTAL: dict[str, dict[str, Rate]] = {
    "place sponge in tray": {"video": (0.22, 0.022), "tecnet": (0.0, 0.0)},
    "place grapes in red bowl": {"video": (0.12, 0.078), "tecnet": (0.20, 0.089)},
    "place apple in paper cup": {"video": (0.14, 0.078), "tecnet": (0.25, 0.097)},
    "wipe tray with sponge": {"video": (0.28, 0.106), "tecnet": (0.15, 0.080)},
    "place banana in ceramic bowl": {"video": (0.075, 0.042), "tecnet": (0.0, 0.0)},
    "pick up bottle": {"video": (0.175, 0.060), "tecnet": (0.0, 0.0)},
    "push purple bowl across the table": {"video": (0.0, 0.0), "tecnet": (0.0, 0.0)},
}
