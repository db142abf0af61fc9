// A 2D family's parameter plane: the members where they sit and the point, dragged to
// move it; and the members around the point with their bilinear weights, as
// clfluid.experiment.family.Family.blend_at finds them (the same arithmetic, so the same
// members and weights as the server's).

const PAD = 18;

// indices into vals and their linear weights at x (Family._axis)
function axis(vals, x) {
  let i = 0;
  while (i < vals.length && vals[i] < x) i++;
  if (vals[i] === x) return [[i, 1]];
  const t = (x - vals[i - 1]) / (vals[i] - vals[i - 1]);
  return [[i - 1, 1 - t], [i, t]];
}

// the parameter values at plane position (t, s) (PlaneStudio.value)
export function planeValue(plane, t, s) {
  return [t, s].map((x, k) => {
    const v = plane.values[k];
    return v[0] + x * (v[v.length - 1] - v[0]);
  });
}

// [{name, weight}] of the members around (t, s), in the server's order
export function planeMembers(plane, t, s) {
  const [x, y] = planeValue(plane, t, s);
  const out = [];
  for (const [i, wi] of axis(plane.values[0], x)) {
    for (const [j, wj] of axis(plane.values[1], y)) {
      const at = [plane.values[0][i], plane.values[1][j]];
      const m = plane.members.find((mm) => mm.at[0] === at[0] && mm.at[1] === at[1]);
      out.push({ name: m ? m.name : `(${at.join(", ")})`, weight: 1 * wi * wj });
    }
  }
  return out;
}

function toCanvas(canvas, plane, at) {
  const [w, h] = [canvas.width - 2 * PAD, canvas.height - 2 * PAD];
  return at.map((v, k) => {
    const vals = plane.values[k];
    const f = (v - vals[0]) / (vals[vals.length - 1] - vals[0]);
    return k === 0 ? PAD + f * w : canvas.height - PAD - f * h;
  });
}

export function drawPlane(canvas, plane, t, s, used) {
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  g.strokeStyle = "#445";
  g.lineWidth = 1;
  for (const [k, vals] of plane.values.entries()) {
    for (const v of vals) {
      const a = toCanvas(canvas, plane, k === 0 ? [v, plane.values[1][0]] : [plane.values[0][0], v]);
      const b = toCanvas(canvas, plane, k === 0 ? [v, plane.values[1].at(-1)] : [plane.values[0].at(-1), v]);
      g.beginPath();
      g.moveTo(...a);
      g.lineTo(...b);
      g.stroke();
    }
  }
  g.font = "10px system-ui, sans-serif";
  for (const m of plane.members) {
    const [x, y] = toCanvas(canvas, plane, m.at);
    const on = used.some((u) => u.name === m.name && u.weight > 0);
    g.fillStyle = on ? "#ffb74d" : "#889";
    g.beginPath();
    g.arc(x, y, on ? 5 : 3.5, 0, 2 * Math.PI);
    g.fill();
  }
  const [px, py] = toCanvas(canvas, plane, planeValue(plane, t, s));
  g.strokeStyle = "#e57373";
  g.lineWidth = 2;
  g.beginPath();
  g.arc(px, py, 7, 0, 2 * Math.PI);
  g.stroke();
  g.fillStyle = "#aab";
  g.fillText(`${plane.keys[0]} →`, PAD, canvas.height - 4);
  g.save();
  g.translate(10, canvas.height - PAD);
  g.rotate(-Math.PI / 2);
  g.fillText(`${plane.keys[1]} →`, 0, 0);
  g.restore();
}

// dragging on the canvas: onMove(t, s, final) with the position clamped to the plane
export function dragPlane(canvas, onMove) {
  const at = (e) => {
    const r = canvas.getBoundingClientRect();
    const x = ((e.clientX - r.left) * canvas.width) / r.width;
    const y = ((e.clientY - r.top) * canvas.height) / r.height;
    const clamp = (v) => Math.round(Math.max(0, Math.min(1, v)) * 1000) / 1000;
    return [clamp((x - PAD) / (canvas.width - 2 * PAD)), clamp((canvas.height - PAD - y) / (canvas.height - 2 * PAD))];
  };
  let dragging = false;
  canvas.addEventListener("pointerdown", (e) => {
    canvas.setPointerCapture(e.pointerId);
    dragging = true;
    onMove(...at(e), false);
  });
  canvas.addEventListener("pointermove", (e) => { if (dragging) onMove(...at(e), false); });
  const end = (e) => {
    if (!dragging) return;
    dragging = false;
    onMove(...at(e), true);
  };
  canvas.addEventListener("pointerup", end);
  canvas.addEventListener("pointercancel", end);
}
