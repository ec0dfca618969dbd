"""The paper's constants, in one visible place (MetaComp, Sec. III and IV-B).

Every function that uses one of these takes it as a keyword argument whose default is read from here,
so a notebook can override any of them per call and a profile can override them per run.
"""

# Loss weights, Eq. (1), (4), (5), (6).
W_SD = 1.0  # sparse-depth consistency weight on the final depth P_t
W_PH = 2.0  # photometric weight on the final depth
W_SM = 0.1  # second-order smoothness weight on the final depth
W_CSD = 1.0  # sparse-depth weight on the coarse depth C_t
W_CPH = 2.0  # photometric weight on the coarse depth
LAMBDA_C = 0.1  # L_{f+c} = L_f + LAMBDA_C * L_c
SSIM_ALPHA = 0.85  # L_ph = alpha/2 (1 - SSIM) + (1 - alpha) L1 (monodepth2's 0.85 / 0.15 split)

# Optimisation (Sec. IV-B, "Implementation details").
BASELINE_LR = 1e-4  # Adam, baseline L_f training
BASELINE_EPOCHS = 15
META_ALPHA = 1e-7  # inner SGD step of BML / DML
META_BETA = 1e-4  # outer Adam step of BML / DML
META_EPOCHS = 10
ONLINE_LR = 1e-6  # gamma: Adam step per frame during online adaptation

# The simpler online-adaptation rules (online.adapt_online modes norm / decoder / mad, option reset_ratio;
# docs/decisions.md, "Online adaptation rules"). MAD's sampler constants are MADNet's online code's.
MAD_DECAY = 0.99  # per adapted frame, the decay of every block's score
MAD_RATE = 0.01  # the weight of a block's loss gain in its score
RESET_WINDOW = 3  # adapted frames (count) whose median loss is the reference of the loss-spike reset

# The held-out correction gate (method.correction_gate; not in the paper; docs/decisions.md, "A gate on DepthNet's
# correction"): the share of a frame's sparse points held out of a second pass, the largest weight of the correction,
# and the seed of the held-out draws (drawn per frame index, the same for every video).
GATE_HOLDOUT_SHARE = 0.2
GATE_ALPHA_MAX = 2.0
GATE_SEED = 0

# Training density of the source domain (VKITTI: binomial sampling of 5 % of the valid pixels), a fraction of pixels.
TRAIN_DENSITY = 0.05
# The paper's test density (KITTI's LiDAR at full resolution, the 5 % of Tables III-V), a fraction of pixels.
TEST_DENSITY = TRAIN_DENSITY
# The vkitti-like source's "scan_thinned" pattern: the scanner aimed at this fraction of the pixels (it reaches ~22 % at
# 64 x 224, where the real drives' LiDAR as read covers ~29 %), then thinned at random to the source density: the
# pattern of the real target's protocol (its LiDAR thinned to 5 %; docs/decisions.md, "The source's sensor pattern").
SCAN_THINNED_FROM = 0.30

# The six conditions of VKITTI (Table V's columns, the vkitti-like world's renderings), in the paper's order.
CONDITIONS = ("clone", "fog", "morning", "overcast", "rain", "sunset")

# BML / DML inner step (docs/decisions.md, "Inner update rule"): the paper's literal rule is SGD at META_ALPHA ("paper");
# the profiles use "adam", Adam's first step at the online rate, linear below the INNER_FLOOR quantile of |g| per group.
INNER_RULE = "adam"
INNER_FLOOR = 0.5
# The noise-floor control (docs/decisions.md, "Noise-floor control"): L_f continued from the meta runs' checkpoint with
# every weight multiplied by (1 + NULL_JITTER * z), z ~ N(0, 1): a perturbation far below any learning signal (one
# Adam step at 1e-3 moves a weight of 0.1 by ~1e-2 relative), so its difference to the control is pure training noise.
NULL_JITTER = 1e-7
