from slung_env.tasks import register_task

register_task("hover_random_target", "tests.tasks.random_target:RandomTargetHover")
