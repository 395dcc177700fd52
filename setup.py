"""ament_python package definition; also installs into a plain venv (make setup)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "caustic_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    package_data={PACKAGE: ["models/*.onnx", "models/*.md", "py.typed"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml", "LICENSE"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
    ],
    # ROS packages come from rosdep (package.xml) on a ROS install and from the pinned
    # requirements files in a venv; nothing here pulls them in.
    install_requires=["setuptools"],
    extras_require={
        "train": ["torch", "torchvision", "onnx"],
        "eval": ["matplotlib", "pycolmap==4.2.1"],
    },
    zip_safe=False,
    maintainer="caustic_ros developers",
    maintainer_email="caustic-ros@example.org",
    description="Caustic masks for underwater camera images (ONNX), live on ROS 2 topics and offline on bags.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "caustic-ros = caustic_ros.cli:main",
            "caustic_mask_node = caustic_ros.nodes.mask_node:main",
            "caustic_feature_node = caustic_ros.nodes.stereo_node:feature_main",
            "caustic_odometry_node = caustic_ros.nodes.stereo_node:odometry_main",
            "caustic_corrector_node = caustic_ros.nodes.stereo_node:corrector_main",
        ],
    },
)
