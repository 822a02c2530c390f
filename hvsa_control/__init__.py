"""hvsa_control: control laws, controller-side models, references and analysis.

Nothing in the math modules imports rclpy; nodes and command-line tools are thin adapters.
"""

__version__ = '0.1.0'
