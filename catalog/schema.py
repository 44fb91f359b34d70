"""The catalogue's schema as forward migrations: MIGRATIONS[i] takes version i to i + 1.

Append a migration for every change; never edit one that has shipped.
"""

MIGRATIONS: tuple[str, ...] = (
    # 0 -> 1: sessions, their manifests, shots, stored objects, ingested images.
    """
    CREATE TABLE sessions (
        id          INTEGER PRIMARY KEY,
        name        TEXT NOT NULL UNIQUE,
        created_at  TEXT NOT NULL
    );
    CREATE TABLE manifests (
        id          INTEGER PRIMARY KEY,
        session_id  INTEGER NOT NULL REFERENCES sessions(id),
        sha256      TEXT NOT NULL,
        root        TEXT NOT NULL,
        text        TEXT NOT NULL,
        created_at  TEXT NOT NULL,
        UNIQUE (session_id, sha256, root)
    );
    CREATE TABLE shots (
        id             INTEGER PRIMARY KEY,
        manifest_id    INTEGER NOT NULL REFERENCES manifests(id),
        shot_index     INTEGER NOT NULL,
        file           TEXT NOT NULL,
        role           TEXT NOT NULL CHECK (role IN ('chart', 'sample', 'dark')),
        material       TEXT,
        split          TEXT CHECK (split IN ('fit', 'holdout')),
        configuration  TEXT NOT NULL,
        UNIQUE (manifest_id, shot_index)
    );
    CREATE TABLE objects (
        sha256      TEXT PRIMARY KEY,
        bytes       INTEGER NOT NULL,
        created_at  TEXT NOT NULL
    );
    CREATE TABLE images (
        id                INTEGER PRIMARY KEY,
        shot_id           INTEGER NOT NULL REFERENCES shots(id),
        raw_sha256        TEXT NOT NULL,
        raw_bytes         INTEGER NOT NULL,
        recipe            TEXT NOT NULL,
        object_sha256     TEXT NOT NULL REFERENCES objects(sha256),
        mask_sha256       TEXT REFERENCES objects(sha256),
        width             INTEGER NOT NULL,
        height            INTEGER NOT NULL,
        iso               REAL NOT NULL,
        exposure_s        REAL NOT NULL,
        f_number          REAL NOT NULL,
        scale             REAL NOT NULL,
        clipped_fraction  REAL NOT NULL,
        dark_image_id     INTEGER REFERENCES images(id),
        seconds           REAL NOT NULL,
        created_at        TEXT NOT NULL,
        UNIQUE (shot_id, raw_sha256, recipe)
    );
    CREATE INDEX images_by_shot ON images(shot_id);
    """,
    # 1 -> 2: renders of a shot's configuration with an appearance model.
    """
    CREATE TABLE renders (
        id              INTEGER PRIMARY KEY,
        shot_id         INTEGER NOT NULL REFERENCES shots(id),
        image_id        INTEGER NOT NULL REFERENCES images(id),
        model           TEXT NOT NULL,
        parameters      TEXT NOT NULL,
        quality         TEXT NOT NULL,
        spp             INTEGER NOT NULL,
        seed            INTEGER NOT NULL,
        width           INTEGER NOT NULL,
        height          INTEGER NOT NULL,
        seconds         REAL NOT NULL,
        noise           REAL NOT NULL,
        fibers_kept     INTEGER NOT NULL,
        control_points  INTEGER NOT NULL,
        variant         TEXT NOT NULL,
        object_sha256   TEXT NOT NULL REFERENCES objects(sha256),
        created_at      TEXT NOT NULL
    );
    CREATE INDEX renders_by_shot ON renders(shot_id, model);
    """,
    # 2 -> 3: colour calibrations of chart shots (Khungurn et al. 2015, supplementary Section 4: the white-constrained matrix).
    """
    CREATE TABLE calibrations (
        id              INTEGER PRIMARY KEY,
        shot_id         INTEGER NOT NULL REFERENCES shots(id),
        image_id        INTEGER NOT NULL REFERENCES images(id),
        matrix          TEXT NOT NULL,
        anchor_index    INTEGER NOT NULL,
        white_residual  REAL NOT NULL,
        mean_delta_e    REAL NOT NULL,
        verdict         TEXT NOT NULL,
        report          TEXT NOT NULL,
        spp             INTEGER NOT NULL,
        seconds         REAL NOT NULL,
        created_at      TEXT NOT NULL
    );
    CREATE INDEX calibrations_by_shot ON calibrations(shot_id);
    """,
    # 3 -> 4: fits of a material's fiber parameters, their per-shot evaluations, and renders made from a fit.
    """
    CREATE TABLE fits (
        id              INTEGER PRIMARY KEY,
        session_id      INTEGER NOT NULL REFERENCES sessions(id),
        material        TEXT NOT NULL,
        model           TEXT NOT NULL,
        calibration_id  INTEGER REFERENCES calibrations(id),
        parameters      TEXT NOT NULL,
        initial         TEXT NOT NULL,
        settings        TEXT NOT NULL,
        history         TEXT NOT NULL,
        loss            REAL NOT NULL,
        iterations      INTEGER NOT NULL,
        seconds         REAL NOT NULL,
        variant         TEXT NOT NULL,
        plot            TEXT,
        created_at      TEXT NOT NULL
    );
    CREATE INDEX fits_by_material ON fits(session_id, material);
    ALTER TABLE renders ADD COLUMN fit_id INTEGER REFERENCES fits(id);
    CREATE TABLE fit_evaluations (
        id          INTEGER PRIMARY KEY,
        fit_id      INTEGER NOT NULL REFERENCES fits(id),
        shot_id     INTEGER NOT NULL REFERENCES shots(id),
        render_id   INTEGER NOT NULL REFERENCES renders(id),
        split       TEXT NOT NULL CHECK (split IN ('fit', 'holdout')),
        loss        REAL NOT NULL,
        rmse        REAL NOT NULL,
        pixels      INTEGER NOT NULL
    );
    CREATE INDEX fit_evaluations_by_fit ON fit_evaluations(fit_id);
    """,
    # 4 -> 5: comparisons of a render with its calibrated photograph: metrics and error images.
    """
    CREATE TABLE comparisons (
        id                   INTEGER PRIMARY KEY,
        render_id            INTEGER NOT NULL REFERENCES renders(id),
        image_id             INTEGER NOT NULL REFERENCES images(id),
        shot_id              INTEGER NOT NULL REFERENCES shots(id),
        calibration_id       INTEGER REFERENCES calibrations(id),
        model                TEXT NOT NULL,
        split                TEXT NOT NULL CHECK (split IN ('fit', 'holdout')),
        aligned              INTEGER NOT NULL,
        shift_y              REAL NOT NULL,
        shift_x              REAL NOT NULL,
        rmse                 REAL NOT NULL,
        relative_mse         REAL NOT NULL,
        relative_epsilon     REAL NOT NULL,
        ssim                 REAL NOT NULL,
        ssim_exposure        REAL NOT NULL,
        flip                 REAL NOT NULL,
        delta_e              REAL NOT NULL,
        pixels               INTEGER NOT NULL,
        photo_sha256         TEXT NOT NULL REFERENCES objects(sha256),
        relative_sha256      TEXT NOT NULL REFERENCES objects(sha256),
        false_colour_sha256  TEXT NOT NULL REFERENCES objects(sha256),
        flip_sha256          TEXT NOT NULL REFERENCES objects(sha256),
        seconds              REAL NOT NULL,
        created_at           TEXT NOT NULL
    );
    CREATE INDEX comparisons_by_shot ON comparisons(shot_id, model);
    """,
    # 5 -> 6: a render's job key (the content address of its inputs: a re-run finds it) and the target
    # noise it rendered to (NULL: a fixed spp).
    """
    ALTER TABLE renders ADD COLUMN job_key TEXT;
    ALTER TABLE renders ADD COLUMN target_noise REAL;
    CREATE INDEX renders_by_job_key ON renders(job_key);
    """,
    # 6 -> 7: the comparison metrics at the scale a procedural fabric can match (`compare.texture`) and the yarn
    # period in pixels they were computed at; NULL in comparisons made before them (and where not defined).
    """
    ALTER TABLE comparisons ADD COLUMN yarn_scale_px REAL;
    ALTER TABLE comparisons ADD COLUMN yarn_scale_error REAL;
    ALTER TABLE comparisons ADD COLUMN histogram_distance REAL;
    ALTER TABLE comparisons ADD COLUMN spectrum_distance REAL;
    """,
    # 7 -> 8: flat-field shots (role 'flat') and the flat each image was divided by (NULL: none). Widening a
    # CHECK leaves every stored row valid, so the table's SQL is edited in place (SQLite's documented procedure
    # for such changes, "Making Other Kinds Of Table Schema Changes"); RESET reloads this connection's schema
    # and the ALTER TABLE after it bumps the schema cookie, so other connections reload theirs.
    """
    PRAGMA writable_schema = ON;
    UPDATE sqlite_schema SET sql = replace(sql, 'role IN (''chart'', ''sample'', ''dark'')',
                                           'role IN (''chart'', ''sample'', ''dark'', ''flat'')')
        WHERE type = 'table' AND name = 'shots';
    PRAGMA writable_schema = RESET;
    ALTER TABLE images ADD COLUMN flat_image_id INTEGER REFERENCES images(id);
    """,
    # 8 -> 9: whether a comparison's spectrum distance took the render's noise out of its spectrum (1), or was
    # computed without the render's noise image (0: a render stored before renders kept one); NULL before.
    """
    ALTER TABLE comparisons ADD COLUMN spectrum_noise_removed INTEGER;
    """,
    # 9 -> 10: the weave's period in pixels in the photograph and in the render (NULL before, or where an image
    # shows none).
    """
    ALTER TABLE comparisons ADD COLUMN photo_period_px REAL;
    ALTER TABLE comparisons ADD COLUMN render_period_px REAL;
    """,
    # 10 -> 11: the direction (degrees) along which both periods are measured, the photograph's strongest
    # frequency's (NULL before, when each period was its image's radially averaged spectrum's peak), and the
    # version of the metrics' definitions that computed the comparison (NULL before).
    """
    ALTER TABLE comparisons ADD COLUMN weave_direction_deg REAL;
    ALTER TABLE comparisons ADD COLUMN metrics_version INTEGER;
    """,
)

SCHEMA_VERSION = len(MIGRATIONS)
