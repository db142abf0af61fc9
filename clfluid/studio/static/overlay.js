// Centre curves drawn on a canvas over an image, in the image's pixels.

export const COLOURS = { first: "#4fc3f7", second: "#ffb74d", between: "#e57373",
                          member0: "#4fc3f7", member1: "#81c784", member2: "#ffb74d", member3: "#ba68c8" };

export function drawCurves(canvas, curves, which) {
  canvas.width = curves.width;
  canvas.height = curves.height;
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  const lw = Math.max(1.5, curves.width / 256);
  for (const name of which) {
    const c = curves[name];
    if (!c || c.pixels.length < 1) continue;
    g.strokeStyle = COLOURS[name];
    g.fillStyle = COLOURS[name];
    g.lineWidth = lw;
    g.beginPath();
    c.pixels.forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y)));
    g.stroke();
    if (name === "between") {
      for (const [x, y] of c.pixels) {
        g.beginPath();
        g.arc(x, y, 1.5 * lw, 0, 2 * Math.PI);
        g.fill();
      }
    }
  }
}

export function clear(canvas) {
  canvas.getContext("2d").clearRect(0, 0, canvas.width, canvas.height);
}
