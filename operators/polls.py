"""Poll checks shared by operators, each saying what is missing when it fails (the greyed-out
button's tooltip)."""


def active_clip(cls, context):
    if context.scene is None or context.scene.active_clip is None:
        cls.poll_message_set("Open the footage in the Clip Editor: the scene needs an active movie clip")
        return False
    return True
