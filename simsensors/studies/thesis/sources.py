"""Where the thesis states each of its findings: section and figure, with our paraphrase of the statement.

The thesis: F. Čacký, "Creation of 3D model using common depth sensors and its limitations", bachelor's
thesis, Czech Technical University in Prague, 2022. Its text has no page numbers; the paraphrases are ours, not
quotations. :mod:`simsensors.studies.thesis.findings` shows them beside each finding's criterion.
"""
from __future__ import annotations

__all__ = ["SOURCES"]

#: where the thesis states each finding (section, figure; the thesis text used has no page numbers) and our
#: paraphrase of the statement (not a quotation)
SOURCES = {
    "1a": ("section 5.1, figure 5.1 (also figure 4.5)",
           "On both datasets of shiny metal spheres the ToF bends the spheres into cones, which the large spacing "
           "error shows."),
    "1b": ("section 5.1, figure 5.1",
           "The ToF's radius error appears to shrink as the distance grows, probably because the reflection "
           "gets weaker."),
    "1c": ("section 5.1, figure 5.1",
           "On the matte wooden spheres the ToF's error is much smaller; it captures those spheres fairly well."),
    "1d": ("section 5.1, figure 5.1",
           "The D415 gets radius and spacing right on shiny and matte spheres alike, with no systematic change "
           "over the distances measured (500-800 mm, section 4.4)."),
    "1e": ("section 5.1, figures 5.1 and 4.5",
           "The OAK-D-Lite's sphere clouds are so noisy that they do not look like sphere caps, so RANSAC cannot "
           "fit the spheres accurately."),
    "2a": ("section 5.2.1, figure 5.2",
           "With the board parallel to the sensor, the ToF distorts the flat form least of the three cameras."),
    "2b": ("section 5.2.1, figure 5.2",
           "Near, the D415 is about as flat as the ToF; with distance it distorts progressively more, with both "
           "presets."),
    "2c": ("section 5.2.1, figure 5.2",
           "Near, the OAK-D-Lite's board is very noisy; far, it places the whole board at one depth, i.e. perfectly "
           "flat, and the box plot's mean sits above zero only because of a few outliers."),
    "3a": ("section 5.2.1, figure 5.2",
           "At higher incidence the D415 and the ToF both distort the board strongly, put down to the angle "
           "together with the wood's surface; near, the two are again similar."),
    "3b": ("section 5.2.1, figure 5.2",
           "At higher incidence the OAK-D-Lite no longer gives a uniform depth and has the largest flat-form "
           "error."),
    "4a": ("section 5.2.2, figure 5.3",
           "The ToF and the D415 are far flatter on the concrete wall than on the wooden board; why is left open "
           "(surface texture, IR reflectivity)."),
    "4b": ("section 5.2.2, figure 5.3",
           "The concrete's many visual key points let the OAK-D-Lite do much better, on a par with the other two "
           "cameras at low range."),
    "5a": ("section 5.3.1, figure 5.4",
           "At 0 deg all three cameras get the board's mean distance about right at short range; the same "
           "section has the ToF depart from the truth from about 1000 mm on, so short range is below that."),
    "5b": ("section 5.3.1, figure 5.4",
           "From about 1000 mm the ToF departs clearly from the truth and reads the board ever farther with "
           "distance."),
    "5c": ("section 5.3.1, figure 5.4",
           "At high incidence the ToF's overestimate is much larger: about 700 mm at 60 deg and 3000 mm."),
    "5d": ("section 5.3.1, figure 5.4", "The D415 measures the board's mean distance accurately."),
    "5e": ("section 5.3.1, figures 5.4 and 5.5",
           "At 0 deg the OAK-D-Lite matches the others; as angle and distance grow it reads the board a little "
           "short, for a reason the point counts do not explain."),
    "6a": ("section 5.3.2, figure 5.6",
           "On the wall the ToF and the D415 get the mean distance reasonably at 0 and 30 deg, with larger errors "
           "at 60 deg."),
    "6b": ("section 5.3.2, figure 5.6",
           "The OAK-D-Lite's wall distance has a large systematic error at every angle, roughly 10-25 % of the "
           "distance between 2000 and 3000 mm."),
    "7a": ("section 5.4, figure 5.8",
           "The OAK-D-Lite could not tell the pocket from the top face: the uniformly black parts offer no key "
           "points."),
    "7b": ("section 5.4.1, figure 5.9", "The ToF resolved the narrow pockets with reasonable accuracy."),
    "7c": ("section 5.4.1, figure 5.9",
           "The D415 could not scan the narrowest cuts, which its projected pattern is not dense enough for."),
    "7d": ("section 5.4.1, figure 5.9", "As the pockets get wider, the ToF and the D415 reach similar accuracy."),
    "7e": ("section 5.4, figure 5.8",
           "Within the distances used, distance matters much only for the 10 x 10 mm pocket."),
    "8a": ("section 5.5, figure 5.10; section 4.7 (100 consecutive frames from about 500 mm)",
           "Only the D415 completed the free-form scan; its High Accuracy and High Density scans hold 4993 and "
           "5561 points and both have a mean error of 2.0 mm."),
    "8b": ("section 4.7, figure 4.18",
           "The ToF distorts the glossy pedal at high incidence so much that rigid ICP could not register the "
           "clouds."),
    "8c": ("section 4.7, figure 4.19",
           "The OAK-D-Lite's depth maps of the pedal were too noisy for any meaningful error to be measured."),
    "9": ("section 5.6, figures 5.11 and 5.12; chapter 6",
          "Decision diagrams for picking a camera for distance and for shape measurement; the discussion calls "
          "active stereo (the D415) a good choice for accurate depth at low to medium range."),
}
