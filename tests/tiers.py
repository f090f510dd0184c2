"""Which tests wait for the exhaustive tier (``-m slow``), beyond those their own file marks.

The default tier (the README's ``python3 -m pytest``) runs every module and every public
behaviour at least once at a tiny size; the exhaustive tier runs everything. A test file marks
its own matrices slow where it defines them (every variant crossed with every teacher, the
resume and seed matrices, every golden variant). ``MOVED`` below lists the single cases moved
to the exhaustive tier to keep the default one within its budget (six minutes on two cores with
an empty compilation cache), each with the default-tier test that runs the same code: a case
moves only where such a test exists. ``conftest.py`` marks them, and refuses an entry that
names no collected test.

Keys are test ids (``file::name``, with ``[parameters]`` for one case of a parametrized test,
without them for every case). ``sampled`` marks the rest of a matrix whose cases differ only in
data (every packaged maze, every field of the config): the default tier runs a spread sample of
it, the exhaustive tier every case."""

import pytest

MOVED: dict[str, str] = {
    # -- resume ---------------------------------------------------------------------------------
    "test_resume_every_loop.py::test_a_killed_run_resumes_to_the_uninterrupted_metrics":
        "each loop's own resume test: test_goal_curriculum.py::test_same_seed_same_metrics_and_a_"
        "resumed_run_matches (goal lists), test_domain_curriculum.py::test_a_run_is_deterministic_"
        "and_resumes_to_the_same_numbers (off-policy goals), test_domain_goalgan.py::test_goal_"
        "gan_trains_end_to_end_and_resumes (goal rounds); the maze's through both faults below",
    "test_resume_every_loop.py::test_sigterm_then_sigkill_and_the_printed_command_resumes"
    "[grad-only-maze-none]":
        "[paired-maze-reject+grad] of the same test: GRAD-only's teacher and loop are PAIRED's",
    "test_training.py::test_killed_run_resumes_to_identical_metrics":
        "test_resume_every_loop.py::test_sigterm_then_sigkill_and_the_printed_command_resumes"
        "[paired-maze-reject+grad] (killed past its checkpoint, resumed to the same metrics)",
    "test_replay_teachers.py::test_a_run_with_a_full_buffer_resumes_to_identical_metrics":
        "test_state_round_trip.py's initial states of every replay teacher (the buffers' leaves "
        "round-trip) and the maze's resume through both faults",
    "test_run_safety.py::test_sigterm_checkpoints_and_the_printed_command_resumes":
        "test_resume_every_loop.py::test_sigterm_then_sigkill_and_the_printed_command_resumes"
        "[paired-maze-reject+grad] (SIGTERM, the printed command, resume)",
    "test_training.py::test_same_seed_same_metrics":
        "test_golden_metrics.py's default cases (the same seed gives the numbers recorded) and "
        "test_training.py::test_trainers_of_one_config_share_its_programs_and_not_its_numbers "
        "(another seed, other numbers)",
    # -- seeds in one program -------------------------------------------------------------------
    "test_seed_independence.py::test_a_seed_logs_the_same_bits_whichever_seed_shares_its_program":
        "test_seeds.py::test_each_seed_matches_the_seed_run_alone[dr-reject] (a seed "
        "that matches its run alone cannot depend on the seeds beside it)",
    "test_goal_curriculum.py::test_each_seed_matches_the_seed_run_alone":
        "test_seeds.py::test_each_seed_matches_the_seed_run_alone[dr-reject] (the same "
        "vmapped trainer)",
    "test_domain_curriculum.py::test_seeds_in_one_program_match_the_seeds_trained_alone":
        "test_seeds.py::test_each_seed_matches_the_seed_run_alone[dr-reject] (the same "
        "vmapped trainer)",
    "test_seeds.py::test_each_seed_directory_is_a_single_seed_run":
        "test_seeds.py::test_resumed_seeds_continue_and_disagreeing_checkpoints_are_refused "
        "(reads each seed's folder)",
    # -- one teacher or loop end to end, where another case of it runs in the default tier ------
    "test_replay_teachers.py::test_every_replay_teacher_runs_with_every_zone_variant[plr-none]":
        "test_replay_teachers.py::test_robust_plr_never_updates_on_a_new_level[plr-False] (PLR's "
        "update, ten times)",
    "test_replay_teachers.py::test_every_replay_teacher_runs_with_every_zone_variant[accel-none]":
        "test_replay_teachers.py::test_accel_mutants_differ_from_their_parents_by_at_most_the_"
        "edit_count (ACCEL's update, ten times)",
    "test_replay_teachers.py::test_every_replay_teacher_runs_with_every_zone_variant"
    "[robust-plr-none]":
        "[robust-plr-reject+grad] of the same test and test_robust_plr_never_updates_on_a_new_"
        "level[robust-plr-True]",
    "test_replay_teachers.py::test_every_replay_teacher_runs_with_every_zone_variant"
    "[accel-reject+grad]":
        "[robust-plr-reject+grad] of the same test (REJECT and GRAD on the level buffer ACCEL "
        "shares); test_seeds.py's seeds in one program",
    "test_replay_teachers.py::test_every_replay_teacher_runs_with_every_zone_variant"
    "[plr-reject+grad]":
        "[robust-plr-reject+grad] of the same test (the same teacher, its robust flag aside)",
    "test_replay_teachers.py::test_every_replay_teacher_runs_with_every_zone_variant"
    "[sfl-reject+grad]":
        "[sfl-none] and [robust-plr-reject+grad] of the same test (SFL's loop; REJECT and GRAD "
        "on a replay teacher)",
    "test_paired.py::test_variant_end_to_end[dr+none]":
        "test_training.py's reference run (DR drawing a new level per episode, 200 updates through "
        "the command line, its rows read by test_run_directory_layout) and test_report.py's DR "
        "sweep",
    "test_paired.py::test_variant_end_to_end[paired+none]":
        "test_resume_every_loop.py::test_sigterm_then_sigkill_and_the_printed_command_resumes"
        "[paired-maze-reject+grad] (PAIRED's whole run, through the command line)",
    "test_paired.py::test_variant_end_to_end[paired+reject+grad]":
        "test_resume_every_loop.py::test_sigterm_then_sigkill_and_the_printed_command_resumes"
        "[paired-maze-reject+grad]",
    "test_paired.py::test_variant_end_to_end[dr+reject]":
        "test_zpd.py::test_dr_reject_run_logs_diagnostics_in_range (DR with REJECT, whole run)",
    "test_goal_curriculum.py::test_every_variant_runs_end_to_end":
        "test_goal_curriculum.py::test_same_seed_same_metrics_and_a_resumed_run_matches and "
        "test_reject_trains_only_on_accepted_goals_and_labels_them_by_its_criterion (Goal GAN's "
        "loop with and without REJECT)",
    "test_domain_curriculum.py::test_every_variant_trains_end_to_end[paired-none-domains0]":
        "[paired-reject+grad-domains3] of the same test and test_a_run_is_deterministic_and_"
        "resumes_to_the_same_numbers",
    "test_domain_curriculum.py::test_every_variant_trains_end_to_end[paired-reject-domains1]":
        "[paired-reject+grad-domains3] of the same test (REJECT and GRAD together)",
    "test_domain_curriculum.py::test_every_variant_trains_end_to_end[grad-only-none-domains4]":
        "[paired-reject+grad-domains3] of the same test and test_grad_pays_the_teacher_regret_"
        "times_the_gradient_norm[grad_only]",
    "test_domain_goalgan.py::test_goal_gan_trains_end_to_end_and_resumes[none]":
        "[reject] of the same test (the same loop with REJECT on)",
    "test_ant_curriculum.py::test_the_maze_ant_with_reject_trains_end_to_end":
        "the point U-maze's Goal GAN loop (test_goal_curriculum.py), the same loop on another "
        "goal world, and test_ant.py's maze-ant physics",
    "test_paired.py::test_paired_teacher_learns_to_put_the_goal_top_left":
        "test_paired.py's teacher-update tests on the module's PAIRED parts (the teacher's PPO "
        "update and its reward); test_training.py::test_student_learns_small_mazes (the same "
        "PPO learning)",
    "test_domain_curriculum.py::test_every_variant_trains_end_to_end[paired-reject+grad-domains3]":
        "test_domain_curriculum.py::test_a_whole_run_writes_its_rows_evaluations_goals_and_"
        "pictures (the same run, the same checks) and test_a_run_is_deterministic_and_resumes_to_"
        "the_same_numbers",
    "test_domain_curriculum.py::test_grad_pays_the_teacher_regret_times_the_gradient_norm"
    "[grad_only]":
        "[multiply] of the same test (the same function, its mode aside)",
    "test_zpd.py::test_all_rejected_skips_the_student_update_unless_asked[False]":
        "[True] of the same test (the same update, the setting flipped)",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[goalgan-ant-reject]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[paired-reach-reject+grad]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[paired-walker-reject+grad]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[goalgan-ant-maze-reject]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[goalgan-toss-reject]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[goalgan-reach-reject]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[goalgan-walker-reject]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[grad-only-walker-reject]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[goalgan-point-spiral-reject]":
        "[goalgan-point-umaze-reject] of the same test: the same loop and world kind, another "
        "layout",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[grad-only-toss-reject]":
        "[grad-only-point-mass-reject] and [paired-toss-reject+grad] of the same test: GRAD-only's "
        "loop on a goal domain, and the toss world's state",
    "test_state_round_trip.py::test_the_initial_state_is_arrays_of_fixed_dtypes_and_round_trips"
    "[grad-only-reach-reject]":
        "the same test on the same loop in another world (paired-toss, grad-only-toss, "
        "goalgan-point-mass, goalgan-point-umaze): the world's state is leaves of the same kinds",
    # -- criteria and diagnostics ---------------------------------------------------------------
    "test_reference.py::test_rejection_rate_is_logged_for_every_variant_with_a_criterion"
    "[paired-none-False-True]":
        "test_rejection_rate_is_logged_..._criterion[dr-none-False-True] and test_zpd.py::test_"
        "the_rejection_rate_counts_the_judged_tasks_only",
    "test_reference.py::test_rejection_rate_is_logged_for_every_variant_with_a_criterion"
    "[dr-none-True-False]":
        "test_training.py::test_run_directory_layout (no rejection rate in any row of the "
        "reference run, DR drawing a new level per episode, and its student trained every update)",
    "test_reference.py::test_rejection_rate_is_logged_for_every_variant_with_a_criterion"
    "[paired-reject-False-True]":
        "test_zpd.py::test_dr_reject_run_logs_diagnostics_in_range (the rate REJECT logs)",
    "test_reject_settings.py::test_goal_gans_reject_reads_its_band":
        "test_goal_curriculum.py::test_reject_trains_only_on_accepted_goals_and_labels_them_by_"
        "its_criterion and test_zpd.py::test_goal_gans_band_excludes_its_ends_and_each_loop_has_"
        "its_criterion",
    # -- physics --------------------------------------------------------------------------------
    "test_ant.py::test_mjx_matches_native_step_by_step":
        "test_walker_mjx.py::test_one_step_from_native_states_matches (the MJX host against "
        "native MuJoCo) and test_ant.py's native checks",
    "test_walker_mjx.py::test_free_rollout_matches_native_in_jit_vmap":
        "test_walker_mjx.py::test_one_step_from_native_states_matches",
    "test_walker_mjx.py::test_first_step_from_the_start_is_a_contact_knife_edge":
        "test_walker_mjx.py::test_one_step_from_native_states_matches (the host's step, the start "
        "left out there): this one watches MJX's float32 contact at the start, MuJoCo's code, not "
        "zone's",
    # -- sweeps, the report and the docs --------------------------------------------------------
    "test_sweep.py::test_ray_backend_runs_cells_reports_failures_and_finishes_only_what_is_missing":
        "test_report.py's sweep (the cells' driver both backends share) and test_sweep.py::test_"
        "ray_backend_needs_an_address",
    "test_sweep.py::test_sweep_runs_every_cell_and_resumes_only_what_is_missing":
        "test_report.py's report fixture (a sweep of two variants, then its report) and test_"
        "sweep.py::test_only_the_named_cells_run_and_the_rest_are_listed_untouched",
    "test_goal_curriculum.py::test_a_sweep_of_both_goalgan_variants_runs_and_indexes_its_cells":
        "test_report.py's sweep and test_study_specs.py (every committed spec expands)",
    "test_docs.py::test_the_block_runs[getting-started.md:9]":
        "test_report.py's sweep and report (the quick start's two steps, at a tiny size)",
    "test_docs.py::test_the_block_runs[guides/own-teacher.md:96]":
        "test_plugins.py::test_the_examples_join_the_tables_and_the_configs_choices and "
        "[guides/own-teacher.md:14] of the same test",
    "test_run_safety.py::test_a_second_writer_is_refused_and_a_dead_writers_lock_taken_over":
        "test_run_safety.py::test_a_sweep_folder_has_one_driver (the same lock)",
    "test_run_safety.py::test_a_real_divergence_is_caught_through_the_command_line":
        "test_run_safety.py::test_a_nan_stops_the_run_keeping_the_last_good_checkpoint (the same "
        "guard, in process)",
}


def sampled(cases, keep: int, ids=None) -> list:
    """``cases`` as ``pytest.param``s, all but ``keep`` of them (spread evenly, the first
    included) marked slow. A case that is a tuple gives one argument per item; ``ids`` names each
    case (a function of it, as pytest's ``ids``)."""
    cases = list(cases)
    chosen = {round(i * len(cases) / keep) for i in range(min(keep, len(cases)))}
    return [pytest.param(*(case if isinstance(case, tuple) else (case,)),
                         id=None if ids is None else ids(case),
                         marks=() if i in chosen else pytest.mark.slow)
            for i, case in enumerate(cases)]
