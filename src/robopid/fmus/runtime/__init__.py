"""What ships inside every robopid FMU: the plant, controller and engine-plant slaves, their base
class, variable tables and robot JSON (the list: :data:`robopid.fmus.build.shipped.SHIPPED_FILES`).

Nothing here imports :mod:`robopid.fmus.build`.
"""
