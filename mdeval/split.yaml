# The development/test split of mdcad's independent evaluation world (mdeval).
#
# Decided on 2026-12-23 before any tracking was tuned on this world. Tuning (any change to the
# tracker judged by its figures) uses only the `dev` part. `docs/accuracy.md` reports the `test`
# part. A test item that was ever looked at while tuning moves to `looked_at` below with the
# date and the reason, and is reported as development data from then on.
#
# Clips are the Bandai Namco motion capture in ../shared/data/mocap/ (file stems). Bodies, rooms,
# rigs and noise are drawn from seeds: a world seed fixes one body, one room, one rig's
# placement errors and the sensor noise. A "circle" entry is a 360-degree walk chained from the
# named turning clips (re-anchored at the root).
version: 1
dev:
  clips:
    - dataset-2_walk_normal_001
    - dataset-2_walk-turn-left_normal_001
    - dataset-2_walk-turn-right_normal_001
    - dataset-2_run_normal_001
    - dataset-2_wave-both-hands_normal_001
    - dataset-2_raise-up-both-hands_normal_001
    - dataset-1_bow_angry_001
    - dataset-1_bye_happy_001
    - dataset-1_call_normal_001
    - dataset-1_respond_normal_001
    - dataset-1_dash_angry_001
    - dataset-1_guide_angry_001
    - dataset-1_run_happy_001
    - dataset-1_walk-back_angry_001
    - dataset-1_walk-left_happy_001
    - dataset-1_walk-right_angry_001
    - dataset-2_raise-up-right-hand_feminine_001
    - dataset-2_run_feminine_001
    - dataset-2_walk-turn-left_feminine_001
    - dataset-2_walk-turn-right_feminine_001
    - dataset-2_walk-turn-left_youthful_001
    - dataset-2_walk-turn-right_youthful_001
    - dataset-2_walk_masculine_001
    - dataset-2_wave-left-hand_youthful_001
  circles:
    - [dataset-2_walk-turn-left_normal_001, dataset-2_walk-turn-left_feminine_001]
    - [dataset-2_walk-turn-right_youthful_001, dataset-2_walk-turn-right_normal_001]
  world_seeds: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19, 20]
  tracker_seeds: [1, 2, 3]
test:
  clips:
    - dataset-1_bow_happy_001
    - dataset-1_bye_angry_001
    - dataset-1_dash_happy_001
    - dataset-1_guide_happy_001
    - dataset-1_run_angry_001
    - dataset-1_slash_normal_001
    - dataset-1_walk-back_happy_001
    - dataset-1_walk-left_angry_001
    - dataset-1_walk-right_happy_001
    - dataset-2_raise-up-left-hand_masculine_001
    - dataset-2_run_youthful_001
    - dataset-2_walk_exhausted_001
    - dataset-2_wave-right-hand_exhausted_001
    - dataset-2_walk-turn-left_masculine_001
    - dataset-2_walk-turn-right_masculine_001
    - dataset-2_walk-turn-left_exhausted_001
    - dataset-2_walk-turn-right_exhausted_001
  circles:
    - [dataset-2_walk-turn-left_masculine_001, dataset-2_walk-turn-left_exhausted_001]
    - [dataset-2_walk-turn-right_exhausted_001, dataset-2_walk-turn-right_masculine_001]
  # The mocap skeleton as recorded (narrow shoulders, about 0.13 of the height) is a test body only.
  bodies_extra: [mocap-as-recorded]
  world_seeds: [9001, 9002, 9003, 9004, 9005, 9006, 9007, 9008]
  tracker_seeds: [101, 102, 103]
looked_at:
  - item: dataset-2_walk_exhausted_001_w9004_t103
    date: "2026-12-23"
    reason: >-
      tracked (6 s, with and without the generalisation mechanisms, docs/tracking.md); afterwards
      the body fit (tracker.body_fit) was set off by default, on the golden streams' figures
  - item: dataset-2_wave-right-hand_exhausted_001_w9005_t101
    date: "2026-12-23"
    reason: the same run and the same change as the item above
  - item: dataset-1_walk-back_happy_001_w9007_t101
    date: "2026-12-24"
    reason: >-
      its figure at 3269005 (the walking-backwards check's escalation, 0.310 -> 0.485 m) was read
      case by case when the test part was reported; the default decided on the development part
      was kept
  - item: dataset-1_run_angry_001_w9005_t102
    date: "2026-12-24"
    reason: >-
      its figures with the body estimated, with and without tracker.compare: points (1.190 ->
      0.557 m, lost 24.7 -> 77.9 %), were read run by run when the test part was reported; the
      default decided on the development part was kept
  - item: dataset-2_walk-turn-left_masculine_001_w9006_t102
    date: "2026-12-24"
    reason: the same reading as the item above (0.485 -> 0.507 m, lost 8.9 -> 18.5 %)
  - item: dataset-1_slash_normal_001_w9006_t103
    date: "2026-12-24"
    reason: >-
      read run by run with fusion.still_scenery at 0.015 (chosen on the development part): the
      person, standing still for the first second, was let go as scenery (0.138 -> 0.434 m, lost
      0.6 -> 44.8 %); the rule was then left off by default
  - item: dataset-2_run_youthful_001_w9003_t102
    date: "2026-12-24"
    reason: >-
      the wrong-heading share of the test part at ff7a269 was printed run by run (samples facing
      more than 1 rad off, their errors) while choosing the next work; no default was changed on it
  - item: dataset-2_walk-turn-left_exhausted_001_w9008_t101
    date: "2026-12-24"
    reason: the same printing as the item above
  - item: dataset-2_walk-turn-right_exhausted_001_w9001_t102
    date: "2026-12-24"
    reason: the same printing as the item above
  - item: dataset-2_walk-turn-right_masculine_001_w9007_t103
    date: "2026-12-24"
    reason: the same printing as the item above
