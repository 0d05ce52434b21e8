#!/usr/bin/env bash
# Installs free wallpaper packages from Debian and copies their photos into one folder for the
# renderer's backgrounds and table / primitive textures:
#   sccn-synth ... --backgrounds ../shared/data/backgrounds --backgrounds "$(scripts/setup_textures.sh)"
# Prints the folder (default ${SCCN_TEXTURES:-$HOME/.cache/sccn/textures}); writes SOURCES.md there
# with each file's package and licence. Nothing is committed to the repository. Idempotent.
# Packages (Debian 12) and licences (their /usr/share/doc/*/copyright):
#   plasma-workspace-wallpapers  KDE Plasma wallpapers, "Files: *" GPL-2+
#   mate-backgrounds             MATE desktop backgrounds, every file GPL-2+
# GPL-2+ places no restriction on using the images (rendering training data from them is use, not
# distribution); the images themselves are not redistributed. gnome-backgrounds is left out: its
# files are WebP, which the renderer does not read.
set -euo pipefail
out="${SCCN_TEXTURES:-$HOME/.cache/sccn/textures}"
pkgs=(plasma-workspace-wallpapers mate-backgrounds)
missing=()
for p in "${pkgs[@]}"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
    echo "setup_textures: installing ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >&2
    apt-get install -y -q --no-install-recommends "${missing[@]}" >&2
fi
mkdir -p "$out"
sources="$out/SOURCES.md"
{
    echo "# Texture and background photos (copied by scripts/setup_textures.sh)"
    echo
    echo "| file | Debian package | licence |"
    echo "|---|---|---|"
} > "$sources"
# KDE: one picture per wallpaper, the smallest one at least 1600 px wide (the renderer reduces
# photos to 1024 px on load anyway)
for d in /usr/share/wallpapers/*/contents/images; do
    name="$(basename "$(dirname "$(dirname "$d")")")"
    pick=""
    best=""
    for f in "$d"/*; do
        b="$(basename "$f")"
        w="${b%%x*}"
        case "$w" in ''|*[!0-9]*) continue ;; esac
        h="${b#*x}"; h="${h%%.*}"
        [ "$w" -ge "$h" ] || continue   # landscape only
        [ "$w" -ge 1600 ] || continue
        if [ -z "$best" ] || [ "$w" -lt "$best" ]; then best="$w"; pick="$f"; fi
    done
    [ -n "$pick" ] || continue
    ext="${pick##*.}"
    cp -f "$pick" "$out/kde-$name.$ext"
    echo "| kde-$name.$ext | plasma-workspace-wallpapers | GPL-2+ |" >> "$sources"
done
# MATE: the nature and abstract photos, one size each
for f in /usr/share/backgrounds/mate/nature/*.jpg /usr/share/backgrounds/mate/abstract/*.jpg \
         /usr/share/backgrounds/mate/desktop/*.jpg; do
    [ -e "$f" ] || continue
    b="$(basename "$f")"
    case "$b" in *_[0-9]*x[0-9]*.jpg) continue ;; esac
    cp -f "$f" "$out/mate-$b"
    echo "| mate-$b | mate-backgrounds | GPL-2+ |" >> "$sources"
done
echo "$out"
