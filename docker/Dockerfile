# telesdm: one image, the same `telesdm` CLI the tests exercise. Pick the role with the command:
#   docker run telesdm server --connect tcp/zenohd:7447
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    TELESDM_CACHE=/home/telesdm/.cache/telesdm

# pybullet and pinocchio ship manylinux wheels; libgomp is what numba's threading layer needs.
RUN apt-get update \
 && apt-get install -y --no-install-recommends libgomp1 \
 && rm -rf /var/lib/apt/lists/*

RUN useradd --create-home --uid 1000 telesdm
WORKDIR /opt/telesdm
COPY pyproject.toml README.md ./
# Every folder that pyproject.toml maps to a package (tests/app/test_deploy_files.py checks).
COPY app ./app
COPY protocol ./protocol
COPY server ./server
COPY client ./client
COPY kinematics ./kinematics
COPY memory ./memory
COPY intent ./intent
COPY experiments ./experiments
COPY mobile ./mobile
RUN pip install . && rm -rf /opt/telesdm/build

USER telesdm
WORKDIR /home/telesdm
# The container is healthy while its process's liveliness token is on the bus.
HEALTHCHECK --interval=15s --timeout=10s --start-period=60s --retries=3 \
  CMD ["telesdm-healthcheck"]
ENTRYPOINT ["telesdm"]
CMD ["--help"]
